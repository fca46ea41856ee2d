"""The measures and tests of docs/replication/RULES.md, against numbers worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fluidfish_lab.analysis import rules, wave

DT = 1.0 / 60.0


def _angles(lags_deg, f=2.0, amps=None, seconds=5.0):
    """Joint angles of a travelling wave: joint j at phase -sum(lags[:j]) behind the front."""
    t = np.arange(int(seconds / DT)) * DT
    phases = np.concatenate([[0.0], np.cumsum(np.radians(lags_deg))])
    amps = amps or [0.3] * len(phases)
    return np.stack([a * np.sin(2 * math.pi * f * t - p) for a, p in zip(amps, phases)], axis=1)


@pytest.mark.parametrize("lags", [[30.0], [172.0], [-122.0], [45.0, 60.0, -20.0, 90.0]])
def test_the_phase_lag_of_a_sine_wave_is_its_phase(lags):
    # A wave at 2 Hz whose joint j+1 lags joint j by lags[j]: the cross-spectrum's phase at f0.
    f0, got = wave.phase_lags(_angles(lags), DT)
    assert f0 == pytest.approx(2.0, abs=0.02)
    np.testing.assert_allclose(got, lags, atol=1.0)


def test_a_lag_of_238_degrees_is_minus_122_the_wave_from_tail_to_head():
    # The case: 5 joints, a cross-correlation lag of -0.15 s at 2.25 Hz is -122 deg,
    # which is the same phase as +238: as a phase on (-180, 180] it is -122 (tail to head).
    _, got = wave.phase_lags(_angles([238.0], f=2.25), DT)
    assert got[0] == pytest.approx(-122.0, abs=1.0)


def test_amplitude_periodicity_and_a_still_joint():
    th = _angles([0.0], amps=[0.3, 0.6])
    m = wave.gait_measures(th, DT)
    # Half the 5-95 % range of a*sin: a * sin(pi/2 * 0.9) = 0.98769 a (the 95th percentile of
    # a uniform phase is at 0.45 of the half period from the crest's one side).
    half = math.sin(0.45 * math.pi)
    assert m["amplitude_5_95_deg"] == pytest.approx(
        [math.degrees(0.3) * half, math.degrees(0.6) * half], rel=0.01
    )
    assert m["periodicity"] > 0.95  # a sine repeats itself after a period
    noise = np.random.default_rng(1).normal(size=(300, 2)) * 0.2
    assert wave.gait_measures(noise, DT)["periodicity"] < 0.5
    still = np.full((300, 2), 0.1) + np.radians(0.2) * np.sin(np.arange(300) * DT * 12)[:, None]
    assert wave.gait_measures(still, DT)["f0_hz"] == [0.0, 0.0]


def test_the_sign_test_counts_ties_against_the_claim():
    # 20 of 30 beyond the margin: P(X >= 20 | 30, 1/2) = 0.0494 by the binomial sum.
    values = [2.0] * 20 + [0.5] * 10  # margin 1: the ten within it are ties, against
    t = rules.sign_test("x", values, 0.0, 1.0)
    assert t.p == pytest.approx(sum(math.comb(30, i) for i in range(20, 31)) / 2**30)
    assert t.p == pytest.approx(0.04937, abs=1e-5) and t.holds(t.p)
    t = rules.sign_test("x", [2.0] * 19 + [0.5] * 11, 0.0, 1.0)
    assert not t.holds(t.p)  # 19 of 30: p = 0.1002
    # 10 trials need 9: P(X >= 9 | 10) = 11/1024.
    assert rules.sign_test("x", [5.0] * 9 + [0.0], 0.0, 1.0).p == pytest.approx(11 / 1024)
    assert rules.sign_test("x", [5.0] * 8 + [0.0] * 2, 0.0, 1.0).p == pytest.approx(56 / 1024)
    # Below the null by more than the margin in most trials: contradicted, not merely "none".
    t = rules.sign_test("x", [-3.0] * 30, 0.0, 1.0)
    assert rules.judge([t]) == ["contradicted"]


def test_holm_and_the_claims_verdict():
    assert rules.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert rules.verdict(["holds", "holds"]) == "holds"
    assert rules.verdict(["holds", "none"]) == "partly holds"
    assert rules.verdict(["none", "contradicted"]) == "contradicted"
    assert rules.verdict(["none"]) == "does not hold"


def test_the_dimensionless_torque_by_hand():
    from fluidfish_lab.analysis.limits import pi_group

    # 2 joints: boxes 0.1 x 0.1 m, C_D 1.5; water, 0.01 N m, reference 12 rad/s:
    # 0.01 / (998.2 * 1.5 * (0.1 * 0.1) * 0.1^3 * 12^2) = 0.0046379; in air 832 times that.
    assert pi_group(0.01, 998.2) == pytest.approx(0.01 / 2.15613, rel=1e-5)
    assert pi_group(0.01, 1.2) == pytest.approx(pi_group(0.01, 998.2) * 998.2 / 1.2)
    # 5 joints: boxes of 0.05 m: S l^3 = 0.05 * 0.1 * 0.05^3.
    assert pi_group(0.01, 998.2, joints=5) == pytest.approx(
        0.01 / (998.2 * 1.5 * 0.005 * 0.05**3 * 144), rel=1e-9
    )


def test_a_kept_sweep_trial_re_runs_from_its_result_to_its_recorded_fitness(tmp_path):
    """A trial of the committed limit sweeps, run again from what its result.json records (its
    condition, seed, generations, population), gives its recorded best fitness and distance bit
    for bit: the sweeps are reproducible from the repository alone."""
    import json
    from pathlib import Path

    from fluidfish_lab.experiment.trial import run_trial
    from fluidfish_lab.grid import Condition, TrialSpec

    trials = Path(__file__).parents[1] / "docs/replication/limits/trials"
    kept = sorted(trials.glob("*tj0.3*/trial-00/result.json"))
    assert kept, "no kept trial of the limit sweeps (docs/replication/limits/trials)"
    r = json.loads(kept[0].read_text())
    cond = Condition(**r["condition"])
    spec = TrialSpec(
        str(tmp_path / "again"),
        cond,
        r["trial"],
        r["seed"],
        r["generations"],
        r["population"],
        steps=cond.steps,
    )
    again = run_trial(spec)
    assert again["best_fitness"] == r["best_fitness"]
    assert again["distance"] == r["distance"]
    assert again["max_torque"] == r["max_torque"] == [cond.joint_torque] * cond.joints
    assert again["max_joint_speed"] == r["max_joint_speed"]


def test_the_grid_is_judged_claim_by_claim_from_its_genomes(tmp_path):
    """A small grid (2 trials, 3 generations): every claim the grid can speak to gets a verdict
    of RULES section 5 and its parts, each trial's gait measured again from its genome."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    from fluidfish_lab.analysis.verdicts import write_verdicts

    out = tmp_path / "grid"
    p = subprocess.run(
        [
            str(Path(sys.prefix) / "bin" / "fluidfish"),
            "experiment",
            "all",
            "--trials",
            "2",
            "--generations",
            "3",
            "--population",
            "6",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    write_verdicts(out, tmp_path / "docs")
    judged = json.loads((tmp_path / "docs" / "rules.json").read_text())
    assert set(judged["claims"]) == {"1", "2", "3", "4", "5", "6", "8"}  # 7: no generation 100
    for c in judged["claims"].values():
        assert c["verdict"] in rules.VERDICTS or c["verdict"].startswith("not yet judged")
    # Claim 2: three parts in each of the six fluids; 3: each of the two joints in each.
    assert len(judged["claims"]["2"]["parts"]) == 18 and len(judged["claims"]["3"]["parts"]) == 12
    # With 2 trials no sign-test part can hold (it needs 6 of 6 at least): none is called held.
    for claim in ("2", "3", "4"):
        assert all(p["outcome"] != "holds" for p in judged["claims"][claim]["parts"])
    md = (tmp_path / "docs" / "rules.md").read_text()  # how they swim, per condition
    j3 = next(line for line in md.splitlines() if line.startswith("| rho998.2-j3 |"))
    assert " 1-2: " in j3 and " 2-3: " in j3 and " 3-4: " not in j3
    cached = sorted(out.glob("rho998.2-j2/trial-*/rules_measures.json"))
    assert len(cached) == 2 and "phase_lag_deg" in json.loads(cached[0].read_text())
    # As a robustness variant (no random search under its physics): claim 4 on 4a, said so.
    write_verdicts(out, tmp_path / "variant", variant=True)
    four = json.loads((tmp_path / "variant" / "rules.json").read_text())["claims"]["4"]
    assert four["verdict"] in rules.VERDICTS and four["scope"].startswith("4a only")
    assert "Claim 4 is judged on 4a only" in (tmp_path / "variant" / "rules.md").read_text()
    # The first N trials of each condition only (the robustness study's default row).
    from fluidfish_lab.analysis.verdicts import load_grid

    assert {len(v) for v in load_grid(out, trials=1).values()} == {1}
    # A variant of another drag law is judged on its own law's trials, not the pressure law's.
    import shutil

    other = tmp_path / "box"
    shutil.copytree(out, other, ignore=shutil.ignore_patterns("bag"))
    for path in other.glob("*/trial-*/result.json"):
        r = json.loads(path.read_text())
        r["condition"]["drag_model"] = "mujoco-box"
        path.write_text(json.dumps(r))
    assert load_grid(other) == {}  # its plan says the pressure law: none of its trials
    plan = json.loads((other / "experiment.json").read_text())
    (other / "experiment.json").write_text(json.dumps(plan | {"drag_model": "mujoco-box"}))
    assert {k: len(v) for k, v in load_grid(other).items()} == {
        k: len(v) for k, v in load_grid(out).items()
    }
    # Another experiment's conditions replace the grid's of the same fluid and joints (the
    # shared torque's row): here one of 3 joints' two trials only.
    topo = tmp_path / "topology"
    (topo / "rho998.2-j3").mkdir(parents=True)
    plan = json.loads((out / "experiment.json").read_text())
    (topo / "experiment.json").write_text(json.dumps(plan | {"trials": 1}))
    shutil.copytree(out / "rho998.2-j3" / "trial-00", topo / "rho998.2-j3" / "trial-00")
    write_verdicts(out, tmp_path / "merged", variant=True, replaced_by=topo)
    merged = json.loads((tmp_path / "merged" / "rules.json").read_text())["trials"]
    assert merged["rho998.2-j3"] == 1 and merged["rho998.2-j5"] == merged["rho1.2-j2"] == 2
    # A condition short of its plan gets no verdict (RULES section 6): refused in one line.
    (topo / "experiment.json").write_text(json.dumps(plan))
    with pytest.raises(ValueError, match=r"^rho998.2-j3 in .* has 1 of its 2 trials") as e:
        write_verdicts(out, tmp_path / "merged", variant=True, replaced_by=topo)
    assert "\n" not in str(e.value)


def test_the_strouhal_number_and_stride_by_hand():
    # A fish moving at 0.1 m/s whose trailing edge swings +-2 cm at 2 Hz: St = 2 * 0.04 / 0.1
    # = 0.8; stride 0.1 / (2 * 0.3) = 1/6 body length a beat. Sampled at 60 Hz, the crest falls
    # half a sample from the nearest one: the excursion read is 0.04 cos(pi / 30).
    t = np.arange(300) * DT
    got = wave.swimming_numbers(0.1 * t, 0.02 * np.sin(2 * math.pi * 2 * t), 2.0, DT, 0.3)
    seen = 0.04 * math.cos(math.pi / 30)
    assert got["speed_m_s"] == pytest.approx(0.1)
    assert got["tail_excursion_m"] == pytest.approx(seen, rel=1e-9)
    assert got["strouhal"] == pytest.approx(2 * seen / 0.1, rel=1e-9)
    assert got["stride_body_lengths"] == pytest.approx(1 / 6)
    assert math.isnan(wave.swimming_numbers(-0.1 * t, t, 2.0, DT, 0.3)["strouhal"])


def test_the_tail_edge_of_a_straight_fish_at_rest_is_its_tail_box_rear_face():
    from fluid_sim_node import SimConfig, open_world
    from fluidfish_lab.analysis.limits import tail_edge_z

    sim = SimConfig(engine="mujoco")
    with open_world(sim) as w:
        w.reset()

        class T:  # one step's record, as the evaluator's trajectory holds it
            body_positions = w.body_positions()[None]
            body_orientations = w.body_orientations()[None]

        z0 = float(w.body_positions()[0, -1, 2])
    # Straight and level: the rear face is at the tail box's own height.
    assert tail_edge_z(T, sim)[0] == pytest.approx(z0, abs=1e-12)


def test_figs_23_to_25_are_the_papers_own(tmp_path):
    """Fig. 23 is x(t) of each topology's median trial (ending at that trial's distance),
    Figs. 24 and 25 the joint angles of the 3- and 5-joint fish, joints named from the head."""
    import csv
    import json
    import subprocess
    import sys
    from pathlib import Path

    fluidfish = str(Path(sys.prefix) / "bin" / "fluidfish")
    out, figs = tmp_path / "grid", tmp_path / "figs"
    topology = ["experiment", "topology", "--trials", "3", "--generations", "3"]
    p = subprocess.run(
        [fluidfish, *topology, "--population", "6", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    p = subprocess.run(
        [fluidfish, "analyze", str(out), "--out", str(figs), "--no-gif"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    rows = list(csv.DictReader(open(figs / "fig23_position.csv")))
    for n in (2, 3, 5):
        dist = sorted(
            json.loads((out / f"rho998.2-j{n}" / f"trial-{k:02d}" / "result.json").read_text())[
                "distance"
            ]
            for k in range(3)
        )
        last = [float(r["x_m"]) for r in rows if r["joints"] == str(n)][-1]
        assert last == pytest.approx(dist[1], abs=1e-12)  # the median of 3
    for fig, n in ((24, 3), (25, 5)):
        header = next(csv.reader(open(figs / f"fig{fig}_joint_angles.csv")))
        assert header[1] == "theta_joint1_front_deg" and header[-1] == f"theta_joint{n}_tail_deg"
        assert len(header) == n + 1
        assert (figs / f"fig{fig}_joint_angles.png").stat().st_size > 10_000


def test_the_wide_sine_grid_contains_the_old_one_and_its_optimum():
    """WIDE_SWEEP holds every gait of SWEEP (the same gaits give the same distances, fish by
    fish of one batch), reaches the controller's Nyquist rate, and its best water gait lies
    inside its frequency range."""
    from fluid_sim_node import SimConfig
    from fluidfish_lab.analysis import gaits

    assert {(f, p, 30.0) for f, p in gaits.SWEEP} <= set(gaits.WIDE_SWEEP)
    assert max(f for f, _, _ in gaits.WIDE_SWEEP) == 30.0  # 60 Hz control: its Nyquist rate
    sim = SimConfig(engine="mujoco")
    old, wide = gaits.best_sine_gaits(sim), gaits.wide_sine_gaits(sim)
    where = {g: k for k, g in enumerate(gaits.WIDE_SWEEP)}
    np.testing.assert_array_equal(old, [wide[where[(f, p, 30.0)]] for f, p in gaits.SWEEP])
    f_best = gaits.WIDE_SWEEP[int(np.argmax(wide))][0]
    assert gaits.WIDE_FREQUENCIES[0] < f_best < gaits.WIDE_FREQUENCIES[-1]


def test_the_wave_as_phase_is_a_circular_mean_over_the_trials():
    """Two trials whose pair lags are 170 and -170 degrees: the same wave, near half a period,
    whose circular mean is 180 (an arithmetic mean would say 0, no wave); 10 and 30 degrees:
    20, with the circular SD sqrt(-2 ln R) of R = cos 10 degrees, by hand; a pair that does not
    oscillate in any trial has no mean."""
    import math

    from fluidfish_lab.analysis.verdicts import wave_phases

    trials = [
        {"phase_lag_deg": [170.0, 10.0, math.nan]},
        {"phase_lag_deg": [-170.0, 30.0, math.nan]},
    ]
    a, b, c = wave_phases(trials)
    assert abs(abs(a["mean_deg"]) - 180.0) < 1e-9 and a["n"] == 2
    assert b["mean_deg"] == pytest.approx(20.0)
    sd = math.degrees(math.sqrt(-2 * math.log(math.cos(math.radians(10.0)))))
    assert b["sd_deg"] == pytest.approx(sd)
    assert c == {"pair": "3-4", "n": 0, "mean_deg": None, "sd_deg": None}
