"""`fluidfish experiment` end to end: trials, SIGKILL and --resume, statistics checked by hand."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from evolution_node import state as saved_state
from fluidfish_lab.experiment import ExperimentError, conditions, plan, trial_seed

FLUIDFISH = Path(sys.prefix) / "bin" / "fluidfish"
SMALL = [
    "experiment",
    "density",
    "--densities",
    "1.2,998.2",
    "--trials",
    "2",
    "--generations",
    "3",
    "--population",
    "6",
    "--jobs",
    "2",
]


def run(out: Path, *extra: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(FLUIDFISH), *SMALL, "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def resume(out: Path, *extra: str) -> subprocess.CompletedProcess:
    """`fluidfish experiment --resume --out OUT`, as an interrupted experiment prints it."""
    return subprocess.run(
        [str(FLUIDFISH), "experiment", "--resume", "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("xp") / "a"
    p = run(out)
    assert p.returncode == 0, p.stderr
    return out


def trial_files(out: Path) -> dict:
    return {
        str(f.relative_to(out)): f.read_text()
        for f in sorted(out.glob("*/trial-*/generations.csv"))
    }


def test_sigkill_then_resume_gives_identical_results(uninterrupted, tmp_path):
    out = tmp_path / "b"
    p = subprocess.Popen(
        [str(FLUIDFISH), *SMALL, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        # Kill the whole run (workers too) once a trial is half-way: its state saved, not finished.
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            mid = [
                s
                for s in out.glob("*/trial-*/state.json")
                if not (s.parent / "result.json").exists()
                and 0 < saved_state.finished(s.parent) < 3
            ]
            if mid:
                break
            time.sleep(0.01)
        else:
            pytest.fail("no trial was caught half-way")
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert not (out / "summary.json").exists()
    again = run(out, "--resume")
    assert again.returncode == 0, again.stderr
    assert trial_files(out) == trial_files(uninterrupted) and len(trial_files(out)) == 4
    assert json.loads((out / "summary.json").read_text()) == json.loads(
        (uninterrupted / "summary.json").read_text()
    )
    for name in ("rho1.2-j2", "rho998.2-j2"):
        for k in range(2):
            a = json.loads((out / name / f"trial-{k:02d}" / "result.json").read_text())
            b = json.loads((uninterrupted / name / f"trial-{k:02d}" / "result.json").read_text())
            assert a == b


def test_statistics_match_a_hand_computation(uninterrupted):
    s = json.loads((uninterrupted / "summary.json").read_text())
    d = {
        name: [
            json.loads((uninterrupted / name / f"trial-{k:02d}" / "result.json").read_text())[
                "distance"
            ]
            for k in range(2)
        ]
        for name in ("rho1.2-j2", "rho998.2-j2")
    }
    for name, (a, b) in d.items():
        lo, hi = min(a, b), max(a, b)
        got = s["conditions"][name]["distance"]
        # Two values: median = their mean, quartiles at 1/4 and 3/4 of the way (linear), SD =
        # |a-b|/sqrt 2.
        assert got["median"] == pytest.approx((a + b) / 2, rel=1e-12)
        assert got["q1"] == pytest.approx(lo + 0.25 * (hi - lo), rel=1e-12)
        assert got["q3"] == pytest.approx(lo + 0.75 * (hi - lo), rel=1e-12)
        assert got["sd"] == pytest.approx(abs(a - b) / np.sqrt(2), rel=1e-12)
    # Spearman over the 4 trials: density ranks (1.5, 1.5, 3.5, 3.5), distance ranks by sorting;
    # rho = Pearson correlation of the ranks.
    x = [1.2, 1.2, 998.2, 998.2]
    y = d["rho1.2-j2"] + d["rho998.2-j2"]
    rx = np.array([1.5, 1.5, 3.5, 3.5])
    ry = np.empty(4)
    ry[np.argsort(y)] = np.arange(1, 5)
    rho = np.corrcoef(rx, ry)[0, 1]
    assert s["claims"]["1"]["spearman_rho"] == pytest.approx(rho, abs=1e-12)
    assert s["claims"]["1"]["n"] == 4 and x


def test_trial_bag_reads_back_with_rosbags(uninterrupted):
    from rosbags.highlevel import AnyReader

    bag = uninterrupted / "rho998.2-j2" / "trial-00" / "bag"
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        stats = [
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages(
                connections=[c for c in reader.connections if c.topic == "/generation_stats"]
            )
        ]
    assert counts["/generation_stats"] == 3 and counts["/best/joint_states"] == 301
    assert [m.generation for m in stats] == [0, 1, 2]
    result = json.loads((bag.parent / "result.json").read_text())
    assert stats[-1].best_fitness_so_far == result["best_fitness"]


def test_seeds_depend_on_experiment_seed_and_index_only():
    assert trial_seed(1, 0) == trial_seed(1, 0) != trial_seed(1, 1) != trial_seed(2, 1)
    names = [c.name for c in conditions("all", baselines=True)]
    assert len(names) == len(set(names)) == 10 and names.count("rho998.2-j2") == 1


def test_the_printed_resume_hint_alone_continues_the_experiment(uninterrupted, tmp_path):
    """`fluidfish experiment --resume --out DIR`, as an interrupted experiment prints it, with
    no other flag: kind and settings come from DIR/experiment.json (here non-default ones), the
    trials to run are planned from them, and a third trial grows the experiment like it."""
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(uninterrupted, out)
    before = (out / "summary.json").read_text()
    p = resume(out)
    assert p.returncode == 0, p.stderr
    assert "2 conditions x 2 trials of 3 generations x 6; 0 trial(s) to run" in p.stdout
    assert (out / "summary.json").read_text() == before
    p = resume(out, "--trials", "3")
    assert p.returncode == 0, p.stderr
    assert "2 conditions x 3 trials of 3 generations x 6; 2 trial(s) to run" in p.stdout
    assert json.loads((out / "rho1.2-j2" / "trial-02" / "result.json").read_text())["trial"] == 2


def _finished_trials(*args: str) -> str:
    """tools/finished_trials.py, as `make robustness-save-NAME` and `robustness-NAME` run it."""
    tool = Path(__file__).resolve().parent.parent / "tools" / "finished_trials.py"
    p = subprocess.run(
        [sys.executable, str(tool), *args], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_finished_trials_kept_in_the_repository_let_a_new_checkout_continue(
    uninterrupted, tmp_path
):
    """Saved without bags or optimiser state, then restored into an empty folder (a new
    machine's runs/): --resume counts every trial as done and gives the same statistics, a
    third trial runs as it would have, and a restore never writes over a file already there."""
    kept = tmp_path / "kept"
    assert "4 finished trial(s)" in _finished_trials("save", str(uninterrupted), str(kept))
    names = sorted(str(p.relative_to(kept)) for p in kept.rglob("*") if p.is_file())
    trials = [f"{c}/trial-0{k}/{f}" for c in ("rho1.2-j2", "rho998.2-j2") for k in (0, 1)
              for f in ("result.json", "generations.csv", "timing.json",
                        "best_genome.json")]  # fmt: skip
    assert names == sorted(
        ["experiment.json", "rho1.2-j2/gaits.json", "rho998.2-j2/gaits.json", *trials]
    )
    new = tmp_path / "new"
    (new / "rho1.2-j2" / "trial-00").mkdir(parents=True)
    mine = new / "rho1.2-j2" / "trial-00" / "result.json"
    mine.write_text((uninterrupted / "rho1.2-j2" / "trial-00" / "result.json").read_text())
    mine.touch()
    before = mine.stat().st_mtime_ns
    assert "18 of 19 kept files (4 trials) restored" in _finished_trials(
        "restore", str(kept), str(new)
    )
    assert mine.stat().st_mtime_ns == before  # not written over
    p = resume(new)
    assert p.returncode == 0, p.stderr
    assert "0 trial(s) to run" in p.stdout
    got, want = (json.loads((d / "summary.json").read_text()) for d in (new, uninterrupted))
    assert got == want
    p = resume(new, "--trials", "3")
    assert p.returncode == 0, p.stderr
    assert "2 trial(s) to run" in p.stdout
    assert json.loads((new / "rho1.2-j2" / "trial-02" / "result.json").read_text())["trial"] == 2
    assert "nothing kept" in _finished_trials("restore", str(tmp_path / "none"), str(new))


def test_resume_with_other_settings_is_refused(uninterrupted):
    with pytest.raises(ExperimentError, match="generations 3 -> 4"):
        plan(uninterrupted, "density", 2, 4, 6, 1, "rcga", "pressure", False, True, [1.2, 998.2])
    p = run(uninterrupted)  # no --resume: the folder is never overwritten
    assert p.returncode == 2 and "--resume" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_an_experiment_from_before_the_engine_choice_resumes_on_pybullet_only(tmp_path):
    """Experiments started before `--engine` ran on PyBullet and say nothing of it: resuming one
    on the CLI's default (MuJoCo) is refused with the reason, on --engine pybullet it goes on."""
    out = tmp_path / "old"
    plan(out, "density", 1, 2, 4, 1, "rcga", "pressure", False, False, [998.2], engine="pybullet")
    meta = json.loads((out / "experiment.json").read_text())
    del meta["engine"]
    (out / "experiment.json").write_text(json.dumps(meta))
    with pytest.raises(ExperimentError, match="engine 'pybullet' -> 'mujoco'"):
        plan(out, "density", 1, 2, 4, 1, "rcga", "pressure", False, True, [998.2], engine="mujoco")
    specs = plan(
        out, "density", 1, 2, 4, 1, "rcga", "pressure", False, True, [998.2], engine="pybullet"
    )
    assert [s.condition.engine for s in specs] == ["pybullet"]


def test_analyze_draws_the_experiment_from_its_bags(uninterrupted, tmp_path):
    import csv

    p = subprocess.run(
        [str(FLUIDFISH), "analyze", str(uninterrupted), "--out", str(tmp_path / "fig")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    rows = list(csv.DictReader(open(tmp_path / "fig" / "fig09_position.csv")))
    for name in ("rho1.2-j2", "rho998.2-j2"):
        final = [float(r["x_median_trial_m"]) for r in rows if r["condition"] == name][-1]
        dists = sorted(
            json.loads((uninterrupted / name / f"trial-{k:02d}" / "result.json").read_text())[
                "distance"
            ]
            for k in range(2)
        )
        # The bag's recorded episode ends where the in-process re-run of the best genome ended.
        assert final == pytest.approx(dists[0], abs=1e-12)
    for fig in (
        "fig09_position",
        "fig10_15_joint_angles",
        "fig16_bend_unbend",
        "fig18_20_fitness",
    ):
        assert (tmp_path / "fig" / f"{fig}.png").stat().st_size > 10_000


@pytest.mark.ros
def test_a_trial_through_ros_equals_the_in_process_trial(uninterrupted, tmp_path):
    out = tmp_path / "ros"
    p = subprocess.run(
        [
            str(FLUIDFISH),
            "experiment",
            "density",
            "--densities",
            "998.2",
            "--trials",
            "1",
            "--generations",
            "3",
            "--population",
            "6",
            "--jobs",
            "1",
            "--via-ros",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    ros = json.loads((out / "rho998.2-j2" / "trial-00" / "result.json").read_text())
    local = json.loads((uninterrupted / "rho998.2-j2" / "trial-00" / "result.json").read_text())
    assert ros.pop("via_ros") is True
    assert ros == local
    assert (out / "rho998.2-j2" / "trial-00" / "generations.csv").read_text().splitlines()[1:] == (
        uninterrupted / "rho998.2-j2" / "trial-00" / "generations.csv"
    ).read_text().splitlines()[1:]
    # --via-ros is the experiment's (experiment.json): `--resume --out DIR`, as an interrupted
    # experiment prints it, runs the trials it adds through the nodes too.
    assert json.loads((out / "experiment.json").read_text())["via_ros"] is True
    more = subprocess.run(
        [str(FLUIDFISH), "experiment", "--resume", "--out", str(out), "--trials", "2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert more.returncode == 0, more.stderr
    added = json.loads((out / "rho998.2-j2" / "trial-01" / "result.json").read_text())
    assert added.get("via_ros") is True


def test_resimulate_reproduces_a_trial_bag_and_refuses_other_physics(uninterrupted, tmp_path):
    import shutil

    import yaml

    bag = uninterrupted / "rho1.2-j2" / "trial-01" / "bag"
    p = subprocess.run(
        [str(FLUIDFISH), "replay", str(bag), "--resimulate"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["max_deviation"] == 0.0
    old = tmp_path / "old"
    shutil.copytree(bag, old)
    meta_path = old / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    run_meta = json.loads(meta["rosbag2_bagfile_information"]["custom_data"]["fluidfish.run"])
    run_meta["physics_version"] = 1
    run_meta["sim"]["drag_model"] = "faces"  # a model this version no longer has
    meta["rosbag2_bagfile_information"]["custom_data"]["fluidfish.run"] = json.dumps(run_meta)
    meta_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    p = subprocess.run(
        [str(FLUIDFISH), "replay", str(old), "--resimulate"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2
    assert (
        len(p.stderr.strip().splitlines()) == 1
        and "physics version 1" in p.stderr
        and "faces" in p.stderr
    )


def _descendants(pid: int) -> set[int]:
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(k) for k in (task / "children").read_text().split()]
            except OSError:
                continue
            out.update(kids)
            todo.extend(kids)
    return out


def _alive(pids) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


def _where(pid: int) -> str:
    """What a process that does not end is doing: its threads' states and kernel wait channels
    (seen twice, only in fresh clones: the parent outliving a SIGKILL by 60 s)."""
    parts = []
    for task in sorted(Path(f"/proc/{pid}/task").glob("*")):
        try:
            state = (task / "stat").read_text().rsplit(")", 1)[1].split()[0]
            wchan = (task / "wchan").read_text().strip() if (task / "wchan").exists() else "?"
            comm = (task / "comm").read_text().strip()
        except OSError:
            continue
        parts.append(f"{task.name} {comm} {state} {wchan}")
    return f"threads: {'; '.join(parts) or 'gone'}; descendants: {sorted(_descendants(pid))}"


def _start_and_catch_workers(out: Path) -> tuple[subprocess.Popen, set[int]]:
    p = subprocess.Popen(
        [str(FLUIDFISH), *SMALL, "--generations", "40", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if any(out.glob("*/trial-*/state.json")):
            return p, _descendants(p.pid)
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGKILL)
    pytest.fail("no trial started")


@pytest.mark.parametrize(
    "sig, group",
    [
        (signal.SIGTERM, False),
        (signal.SIGINT, False),
        (signal.SIGKILL, False),
        (signal.SIGTERM, True),
        (signal.SIGINT, True),
    ],
)
def test_a_signal_to_the_experiment_leaves_no_worker_behind(tmp_path, sig, group):
    """SIGTERM / Ctrl-C: exit 143 / 130 with one line, every worker stopped, whether the signal
    reaches the parent alone or its whole process group (a terminal's Ctrl-C, `kill -TERM
    -<pgid>`, a service manager: the workers get it too, and once died of it, leaving a
    BrokenProcessPool traceback). SIGKILL of the parent alone: the workers die with it
    (PR_SET_PDEATHSIG), no orphans."""
    out = tmp_path / "x"
    p, workers = _start_and_catch_workers(out)
    try:
        assert len(workers) >= 2  # the pool's processes (the queue's feeder is a thread)
        (os.killpg if group else os.kill)(p.pid, sig)
        try:
            p.wait(60)
        except subprocess.TimeoutExpired:
            where = _where(p.pid)
            os.kill(p.pid, signal.SIGUSR1)  # fluidfish prints every thread's stack
            time.sleep(1.0)
            p.kill()
            stacks = p.communicate(timeout=10)[1][-6000:]
            pytest.fail(f"the experiment did not end within 60 s of {sig.name}: {where}\n{stacks}")
        deadline = time.monotonic() + 20
        while _alive(workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(workers), f"workers left after {sig.name}: {_alive(workers)}"
        err = p.stderr.read()
        if sig == signal.SIGKILL:
            assert p.returncode == -signal.SIGKILL
        else:
            assert p.returncode == (143 if sig == signal.SIGTERM else 130), err
            assert "interrupted" in err and "--resume" in err and "Traceback" not in err
            assert "leaked semaphore" not in err, err
            assert (out / "summary.json").exists()
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        for pid in _alive(workers):
            os.kill(pid, signal.SIGKILL)


def test_a_signal_landing_inside_the_pools_machinery_is_acted_on_between_waits(
    tmp_path, monkeypatch
):
    """A Ctrl-C delivered while run_experiment is inside concurrent.futures' wait() must not
    raise there: raised half-way through taking the futures' locks, it would leave one held by
    the main thread, the pool's manager thread would block on it, and the interpreter's exit
    (which joins that thread) would hang. It is recorded and raised at the loop's own check,
    and the pool's worker is gone afterwards."""
    import io
    import multiprocessing

    from fluidfish_lab.experiment import Condition, TrialSpec, pool, run_experiment

    # Long enough (200 generations) that it cannot finish before the signal is acted on.
    spec = TrialSpec(
        str(tmp_path / "t"),
        Condition(998.2, 2),
        0,
        seed=7,
        generations=200,
        population=6,
        steps=60,
    )
    real_wait, calls = pool.wait, []

    def wait_hit_by_a_signal(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGINT)  # its handler runs here, inside the library call
        return real_wait(*args, **kwargs)

    monkeypatch.setattr(
        pool, "wait", wait_hit_by_a_signal
    )  # concurrent.futures.wait, as pool calls it
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt) as info:
        run_experiment([spec], jobs=1, total_trials=1, out=io.StringIO())
    names = [e.name for e in info.traceback]
    # Raised after the pool's machinery, where run_experiment delivers the recorded signal to
    # the handler it had (fluidfish.lifecycle.deliver calls Python's default handler).
    assert names[names.index("run_experiment") + 1 :] in (
        ["deliver"],
        ["deliver", "default_int_handler"],
        [],
    ), names
    assert len(calls) >= 2 and signal.getsignal(signal.SIGINT) is before
    deadline = time.monotonic() + 20
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [c for c in multiprocessing.active_children() if c.name.startswith("SpawnProcess")]


def test_an_interrupted_cmaes_trial_continues_to_the_uninterrupted_result(tmp_path):
    """A CMA-ES trial stopped after generation 2 (state.json holds the told fitnesses) and run
    again ends exactly as one run straight through: same generations.csv and best genome."""
    from fluidfish_lab.experiment import Condition, TrialSpec, run_trial

    cond = Condition(998.2, 2, algorithm="cmaes")

    def spec(name):
        return TrialSpec(
            str(tmp_path / name), cond, 0, seed=7, generations=5, population=6, steps=60
        )

    straight = run_trial(spec("straight"))

    class Stop(Exception):
        pass

    def stop_after_2(s, generation):
        if generation == 2:
            raise Stop()

    with pytest.raises(Stop):
        run_trial(spec("cut"), progress=stop_after_2)
    assert saved_state.finished(tmp_path / "cut") == 3
    seen = []
    again = run_trial(spec("cut"), progress=lambda s, g: seen.append(g))
    assert seen == [3, 4]  # continued, not restarted
    assert (
        again["best_fitness"] == straight["best_fitness"]
        and again["best_so_far"] == straight["best_so_far"]
    )
    assert (tmp_path / "cut" / "generations.csv").read_text() == (
        tmp_path / "straight" / "generations.csv"
    ).read_text()
    assert json.loads((tmp_path / "cut" / "best_genome.json").read_text()) == json.loads(
        (tmp_path / "straight" / "best_genome.json").read_text()
    )


def test_a_trial_saved_by_an_older_fluidfish_runs_again_to_the_same_result(tmp_path, capsys):
    """A trial folder of before the one resume (state.json of RCGA's own state, no config.json)
    cannot be continued: it is said in one line, and the trial runs again from generation 0 to
    exactly the result of a fresh one (same seed)."""
    from fluidfish_lab.experiment import Condition, TrialSpec, run_trial

    cond = Condition(998.2, 2)

    def spec(name):
        return TrialSpec(
            str(tmp_path / name), cond, 0, seed=3, generations=3, population=6, steps=60
        )

    fresh = run_trial(spec("fresh"))
    old = tmp_path / "old"
    old.mkdir()
    (old / "state.json").write_text(
        json.dumps({"optimizer": {"algorithm": "rcga"}, "records": [{}]})
    )
    again = run_trial(spec("old"))
    note = [x for x in capsys.readouterr().err.splitlines() if "older fluidfish" in x]
    assert len(note) == 1 and "runs again from generation 0" in note[0]
    assert again == fresh
    assert (old / "generations.csv").read_text() == (
        tmp_path / "fresh" / "generations.csv"
    ).read_text()


def test_a_torque_budget_is_split_evenly_over_the_joints_and_named(tmp_path):
    """--total-torque (the sensitivity study of the torque per joint): each joint gets the budget
    over the joints, the trials run with it (their sine-gait baseline too), the folders say it,
    and the statistics use the grid's names, the budget being in experiment.json."""
    conds = conditions("topology", engine="mujoco", total_torque=0.02)  # the CLI's default engine
    assert [(c.name, c.max_torque) for c in conds] == [
        ("rho998.2-j2-tau0.02", 0.01),
        ("rho998.2-j3-tau0.02", 0.02 / 3),
        ("rho998.2-j5-tau0.02", 0.004),
    ]
    assert conditions("topology")[2].max_torque == 0.01
    out = tmp_path / "tau"
    p = subprocess.run(
        [
            str(FLUIDFISH),
            "experiment",
            "topology",
            "--total-torque",
            "0.02",
            "--trials",
            "1",
            "--generations",
            "2",
            "--population",
            "4",
            "--jobs",
            "2",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    r5 = json.loads((out / "rho998.2-j5-tau0.02" / "trial-00" / "result.json").read_text())
    assert r5["condition"]["total_torque"] == 0.02
    s = json.loads((out / "summary.json").read_text())
    assert sorted(s["conditions"]) == ["rho998.2-j2", "rho998.2-j3", "rho998.2-j5"]
    assert s["run"]["plan"]["total_torque"] == 0.02 and s["run"]["trials_planned"] == 3
    assert "best_sine_gait" in s["conditions"]["rho998.2-j5"]
    # The same 5-joint trial at 0.004 N m a joint, run by hand: the same numbers.
    from fluidfish_lab.experiment import TrialSpec, run_trial

    spec = TrialSpec(str(tmp_path / "by-hand"), conds[2], 0, trial_seed(1, 0), 2, 4)
    assert run_trial(spec)["distance"] == r5["distance"]
    from fluidfish_lab.experiment.trial import config_of as _config_of

    assert _config_of(spec).sim_config().torque_limit == 0.004
    with pytest.raises(ExperimentError, match="total_torque 0.02 -> None"):
        plan(out, "topology", 1, 2, 4, 1, "rcga", "pressure", False, True, engine="mujoco")
    p = subprocess.run(
        [
            str(FLUIDFISH),
            "experiment",
            "topology",
            "--total-torque",
            "0",
            "--out",
            str(tmp_path / "z"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "positive" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_physics_variants_name_their_folders_and_reach_the_simulator(tmp_path):
    """The robustness study's variants (the speed cap, the control rate, skin friction, added
    mass): each
    condition's folder says them, a trial runs under them (its config.json, its bag and its
    episode measures), the episode stays 5 s at another control rate, and a resume with another
    variant is refused in one line."""
    from fluidfish_lab.bags.reader import read_bag
    from fluidfish_lab.experiment import TrialSpec, run_trial

    (c,) = conditions(
        "density", engine="mujoco", densities=[1.2], max_joint_speed=6, control_rate=120
    )
    assert c.name == "rho1.2-j2-wmax6-hz120" and c.steps == 600
    physics = c.physics()
    assert physics["time_step"] == 1 / 120 and physics["substeps"] == 2  # engine step 1/240 s
    assert physics["max_joint_speed"] == 6
    (f,) = conditions("density", densities=[998.2], skin_friction=0.01)
    assert f.name == "rho998.2-j2-cf0.01" and f.physics()["skin_friction"] == 0.01
    (a,) = conditions("density", engine="mujoco", densities=[998.2], added_mass=1.0)
    assert a.name == "rho998.2-j2-am1" and a.physics()["added_mass"] == 1.0
    with pytest.raises(ExperimentError, match="added_mass needs engine mujoco"):
        conditions("density", engine="pybullet", densities=[998.2], added_mass=1.0)
    trial = run_trial(TrialSpec(str(tmp_path / "am"), a, 0, trial_seed(1, 0), 2, 4))
    assert json.loads((tmp_path / "am" / "config.json").read_text())["added_mass"] == 1.0
    assert read_bag(tmp_path / "am" / "bag").run["sim"]["added_mass"] == 1.0
    assert math.isfinite(trial["distance"])
    result = run_trial(TrialSpec(str(tmp_path / "t"), c, 0, trial_seed(1, 0), 2, 4, steps=c.steps))
    config = json.loads((tmp_path / "t" / "config.json").read_text())
    assert (config["max_joint_speed"], config["time_step"], config["steps"]) == (6, 1 / 120, 600)
    run = read_bag(tmp_path / "t" / "bag").run
    assert (run["sim"]["max_joint_speed"], run["sim"]["time_step"]) == (6, 1 / 120)
    assert run["steps"] == 600
    # In air the servo's cap binds: no joint of the best fish turns faster than 6 rad/s (its
    # fastest bend and unbend are at most the cap, by the servo law omega = clip(30 e, +-cap)).
    assert max(result["bend_speed"] + result["unbend_speed"]) <= 6 + 1e-9
    with pytest.raises(ExperimentError, match="max_joint_speed 6 -> 12"):
        out = tmp_path / "x"
        plan(
            out, "density", 1, 2, 4, 1, "rcga", "pressure", False, False, [1.2], max_joint_speed=6
        )
        plan(
            out, "density", 1, 2, 4, 1, "rcga", "pressure", False, True, [1.2], max_joint_speed=12
        )
    with pytest.raises(ExperimentError, match="control_rate must divide the engine's 240 Hz"):
        conditions("density", control_rate=70)
    with pytest.raises(ExperimentError, match="max_joint_speed must be"):
        conditions("density", max_joint_speed=1e6)


def test_a_constant_command_moves_the_fish_alike_at_any_control_rate():
    """At 120 Hz the network acts twice as often, but the physics is the same engine step
    (1/240 s): a fish held at one target follows the same path, sampled twice as often, to
    rounding (an independent reference: the control rate must not change the physics)."""
    from evolution_node.evaluator import run_episode
    from fluid_sim_node import SimConfig, open_world

    class Hold:
        def reset(self):
            pass

        def targets(self, theta, omega):
            return np.full((1, 2), np.radians(20.0))

    paths = []
    for rate in (60, 120):
        (c,) = conditions("density", engine="mujoco", densities=[998.2], control_rate=rate)
        with open_world(SimConfig(**c.physics())) as w:
            out = run_episode(w, Hold(), c.steps, record=True)
        paths.append(out.trajectory.theta[:, 0])
    slow, fast = paths
    assert len(fast) - 1 == 2 * (len(slow) - 1)  # the start, then every step
    assert np.allclose(fast[::2], slow, atol=1e-9, rtol=0)


def test_a_trial_saved_before_a_setting_existed_resumes_at_its_default(tmp_path):
    """A trial folder whose config.json predates a run setting (here the speed cap, the
    control step and skin friction, run settings since the robustness study) resumes: the run
    had the default, which the resume check assumes, and the trial ends where an uninterrupted
    one does."""
    from fluidfish_lab.experiment import TrialSpec, run_trial

    (c,) = conditions("density", engine="mujoco", densities=[998.2])
    spec = TrialSpec(str(tmp_path / "whole"), c, 0, trial_seed(1, 0), 3, 4)
    whole = run_trial(spec)
    cut = tmp_path / "cut"
    part = TrialSpec(str(cut), c, 0, trial_seed(1, 0), 3, 4)
    run_trial(part)
    (cut / "result.json").unlink()
    saved_state_file = cut / saved_state.FILE
    doc = json.loads(saved_state_file.read_text())
    doc["generations"] = doc["generations"][:1]
    saved_state_file.write_text(json.dumps(doc))
    config = json.loads((cut / "config.json").read_text())
    for name in ("max_joint_speed", "time_step", "skin_friction", "added_mass"):
        del config[name]
    (cut / "config.json").write_text(json.dumps(config))
    assert run_trial(part)["distance"] == whole["distance"]


def test_the_mid_run_elite_resimulated_from_the_trial_bag_is_the_one_the_run_evaluated(
    tmp_path,
):
    """The paper's generation-100 elite (Fig. 17, 19): re-simulated from the trial's bag, under
    the bag's physics, its fitness and distance are bit for bit those recorded in that
    generation; `complete_mid_runs` gives it to every finished trial that ran past generation 99
    (and to no shorter one), and the summary pairs it with the final elite (claim 7)."""
    from fluidfish_lab.analysis.replication import summarize
    from fluidfish_lab.experiment import TrialSpec, run_trial
    from fluidfish_lab.experiment.midrun import complete_mid_runs

    out = tmp_path / "xp"
    plan(out, "density", 2, 101, 4, 1, "rcga", "pressure", False, False, [1.2], engine="mujoco")
    (c,) = conditions("density", engine="mujoco", densities=[1.2])
    for k in range(2):
        run_trial(TrialSpec(str(out / c.name / f"trial-{k:02d}"), c, k, trial_seed(1, k), 101, 4))
    short = tmp_path / "short"
    plan(short, "density", 1, 3, 4, 1, "rcga", "pressure", False, False, [1.2], engine="mujoco")
    run_trial(TrialSpec(str(short / c.name / "trial-00"), c, 0, trial_seed(1, 0), 3, 4))
    assert complete_mid_runs(short) == 0 and not list(short.glob("*/*/midrun.json"))
    assert complete_mid_runs(out) == 2 and complete_mid_runs(out) == 0
    for k in range(2):
        trial = out / c.name / f"trial-{k:02d}"
        mid = json.loads((trial / "midrun.json").read_text())
        rows = (trial / "generations.csv").read_text().splitlines()
        header, row = rows[0].split(","), rows[1 + 99].split(",")
        recorded = dict(zip(header, row))
        assert mid["generation"] == 99 and recorded["generation"] == "99"
        assert mid["fitness"] == float(recorded["best_fitness"])  # bit for bit, as written
        assert mid["distance"] == float(recorded["best_distance"])
    seven = summarize(out)["claims"]["7"]["1.2"]
    assert seven["n"] == 2 and seven["generation"] == 99
    final = [json.loads(p.read_text())["distance"] for p in sorted(out.glob("*/*/result.json"))]
    mids = [json.loads(p.read_text())["distance"] for p in sorted(out.glob("*/*/midrun.json"))]
    assert seven["distance"]["final"]["median"] == pytest.approx(np.median(final))
    assert seven["distance"]["mid"]["median"] == pytest.approx(np.median(mids))


def test_analyze_of_the_first_trials_leaves_the_experiments_own_summary(uninterrupted, tmp_path):
    """`fluidfish analyze OUT --trials K`: figures and summary of trials 0 ... K-1 only, into
    --out (a comparison at equal scale, as the robustness table's default row); the
    experiment's own summary stays that of all its trials; bags refuse the flag in one line."""
    own = (uninterrupted / "summary.json").read_text()
    figs = tmp_path / "first"
    p = subprocess.run(
        [str(FLUIDFISH), "analyze", str(uninterrupted), "--trials", "1", "--out", str(figs)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    s = json.loads((figs / "summary.json").read_text())
    assert {c["trials"] for c in s["conditions"].values()} == {1}
    assert s["run"]["plan"]["trials"] == 1 and s["run"]["plan"]["trials_of_the_experiment"] == 2
    assert s["run"]["trials_finished"] == s["run"]["trials_planned"] == 2
    first = {
        name: c["per_trial"]["distance"][0] for name, c in json.loads(own)["conditions"].items()
    }
    assert {name: c["per_trial"]["distance"][0] for name, c in s["conditions"].items()} == first
    assert (uninterrupted / "summary.json").read_text() == own
    bag = next(uninterrupted.glob("*/trial-00/bag"))
    p = subprocess.run(
        [str(FLUIDFISH), "analyze", str(bag), "--trials", "1", "--out", str(tmp_path / "b")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2 and p.stderr.strip().endswith(
        "--trials selects trials of an experiment folder; these are bags"
    )


def test_a_variant_trials_bag_records_its_physics_and_re_simulates_exactly(tmp_path):
    """A trial under MuJoCo's box model with a speed cap: its bag's metadata holds that
    physics, and `fluidfish replay --resimulate` reproduces its recorded episode exactly from
    the bag alone."""
    from fluidfish_lab.experiment import TrialSpec, run_trial

    (c,) = conditions(
        "density", "rcga", "mujoco-box", densities=[998.2], engine="mujoco", max_joint_speed=6
    )
    assert c.name == "rho998.2-j2-mujoco-box-wmax6"
    run_trial(TrialSpec(str(tmp_path / "t"), c, 0, trial_seed(1, 0), 2, 4))
    p = subprocess.run(
        [str(FLUIDFISH), "replay", str(tmp_path / "t" / "bag"), "--resimulate"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    result = json.loads(p.stdout)
    assert result["episodes"] == 1 and result["max_deviation"] == 0.0


def test_a_damaged_storage_file_is_named_with_what_it_lost(tmp_path):
    """Bytes overwritten inside a bag's .mcap (not a torn end): `analyze` goes on with what it
    can read and says, against metadata.yaml's count of that file, how many messages it lost."""
    import shutil

    import yaml

    from fluidfish_lab.experiment import TrialSpec, run_trial

    (c,) = conditions("density", engine="mujoco", densities=[998.2])
    run_trial(TrialSpec(str(tmp_path / "t"), c, 0, trial_seed(1, 0), 3, 4))
    bag = tmp_path / "bag"
    shutil.copytree(tmp_path / "t" / "bag", bag)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    (entry,) = meta["files"]
    storage = bag / entry["path"]
    data = bytearray(storage.read_bytes())
    third = len(data) // 3
    data[third : third + 2000] = (
        np.random.default_rng(5).integers(0, 256, 2000, np.uint8).tobytes()
    )
    storage.write_bytes(bytes(data))
    p = subprocess.run(
        [str(FLUIDFISH), "analyze", str(bag), "--out", str(tmp_path / "fig"), "--no-gif"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    lost = [line for line in p.stderr.splitlines() if "messages metadata.yaml lists" in line]
    assert len(lost) == 1, p.stderr
    assert f"of the {entry['message_count']} messages metadata.yaml lists could be read" in lost[0]
    assert lost[0].startswith(f"fluidfish: warning: {bag}: {storage.name}: ")


def test_an_experiment_on_a_read_only_filesystem_is_refused_in_one_line(tmp_path):
    """--out on a read-only filesystem (a tmpfs mounted ro; root only): one line, exit 2."""
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a read-only filesystem needs root")
    m = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(ro)])
    if m.returncode != 0:
        pytest.skip("this machine does not allow mounting a tmpfs")
    try:
        p = subprocess.run(
            [str(FLUIDFISH), *SMALL, "--out", str(ro / "xp")],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        subprocess.run(["umount", str(ro)])
    assert p.returncode == 2
    assert p.stderr.strip() == (
        f"fluidfish experiment: error: cannot write the experiment into {ro / 'xp'}: "
        "Read-only file system"
    )


def test_two_bags_of_one_folder_name_are_told_apart_in_analyze(tmp_path):
    """Two bags both named `bag` (every trial's, the demo's): the summary's rows and the files
    named after a bag carry as many parent folders as tell them apart."""
    from fluidfish_lab.analysis.figures import unique_names
    from fluidfish_lab.experiment import TrialSpec, run_trial

    assert unique_names(["/r/demo-1/bag", "/r/demo-2/bag", "/x/other"]) == [
        "demo-1/bag",
        "demo-2/bag",
        "other",
    ]
    (c,) = conditions("density", engine="mujoco", densities=[998.2])
    for k in range(2):
        run_trial(TrialSpec(str(tmp_path / f"trial-{k}"), c, k, trial_seed(1, k), 2, 4))
    p = subprocess.run(
        [
            str(FLUIDFISH),
            "analyze",
            str(tmp_path / "trial-0" / "bag"),
            str(tmp_path / "trial-1" / "bag"),
        ]
        + ["--out", str(tmp_path / "fig"), "--no-gif"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    rows = (tmp_path / "fig" / "summary.md").read_text()
    assert "| trial-0/bag |" in rows and "| trial-1/bag |" in rows


def test_the_optimisers_experiment_plans_each_optimiser_on_the_same_seeds_and_ppo_may_grow(
    tmp_path,
):
    out = tmp_path / "opt"
    args = (2, 3, 6, 1, "rcga", "pressure", False)
    specs = plan(out, "optimisers", *args, False, engine="mujoco")
    names = sorted({s.condition.name for s in specs})
    assert names == [f"rho998.2-j2{x}" for x in ("", "-ars", "-cmaes", "-openes")]
    seeds = {s.condition.algorithm: [] for s in specs}
    for s in specs:
        seeds[s.condition.algorithm].append(s.seed)
    assert len({tuple(v) for v in seeds.values()}) == 1  # trial k: one seed for every optimiser
    grown = plan(out, "optimisers", *args, True, engine="mujoco", ppo=True)
    assert sorted({s.condition.algorithm for s in grown}) == [
        "ars",
        "cmaes",
        "openes",
        "ppo",
        "rcga",
    ]
    with pytest.raises(ExperimentError, match="ppo True -> False"):
        plan(out, "optimisers", *args, True, engine="mujoco", ppo=False)
    # A finished PPO trial of today's settings is left out; one trained otherwise (before the
    # credited reward) stops the resume in one line, naming it.
    from fluidfish_lab.grid import PPO_SETTINGS

    done = next(s for s in grown if s.condition.algorithm == "ppo")
    Path(done.folder).mkdir(parents=True)
    result = Path(done.folder) / "result.json"
    result.write_text(json.dumps({"ppo": dict(PPO_SETTINGS, torch="2.15.0")}))
    again = plan(out, "optimisers", *args, True, engine="mujoco", ppo=True)
    assert done.folder not in {s.folder for s in again} and len(again) == len(grown) - 1
    result.write_text(json.dumps({"ppo": {"gamma": 0.9999, "n_epochs": 10, "minibatches": 10}}))
    with pytest.raises(ExperimentError) as refused:
        plan(out, "optimisers", *args, True, engine="mujoco", ppo=True)
    message = str(refused.value)
    assert "\n" not in message and message.startswith(done.folder)
    assert "other PPO settings (reward None -> 'credited')" in message
    with pytest.raises(ExperimentError, match="optimisers experiment only"):
        conditions("density", ppo=True)
    with pytest.raises(ExperimentError, match="no physics variants"):
        conditions("optimisers", ppo=True, max_joint_speed=24.0)


def dist_names(summary) -> list[str]:
    return [f"rho998.2-j2{'' if a == 'rcga' else '-' + a}" for a in summary]


def test_the_optimisers_statistics_match_a_hand_computation(tmp_path):
    """`fluidfish experiment optimisers` end to end at a toy scale: the four optimisers' trials,
    and their table's medians, Mann-Whitney U against the RCGA and Holm correction recomputed
    here from the trials' result.json files (the U statistic by counting pairs)."""
    out = tmp_path / "opt"
    p = subprocess.run(
        [
            str(FLUIDFISH),
            "experiment",
            "optimisers",
            "--trials",
            "3",
            "--generations",
            "2",
            "--population",
            "6",
            "--out",
            str(out),
            "--jobs",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    summary = json.loads((out / "summary.json").read_text())["optimisers"]
    assert sorted(summary) == ["ars", "cmaes", "openes", "rcga"]
    dist = {
        a: [
            json.loads(
                (
                    out
                    / f"rho998.2-j2{'' if a == 'rcga' else '-' + a}"
                    / f"trial-{k:02d}"
                    / "result.json"
                ).read_text()
            )["distance"]
            for k in range(3)
        ]
        for a in summary
    }
    raw = []
    for a in ("cmaes", "ars", "openes"):
        row = summary[a]
        assert row["distance"]["median"] == sorted(dist[a])[1] and row["episodes"] == 12
        u = sum((x > y) + 0.5 * (x == y) for x in dist[a] for y in dist["rcga"])
        assert row["U"] == u
        assert row["rank_biserial"] == pytest.approx(2 * u / 9 - 1)
        raw.append(row["p"])
    order = np.argsort(raw)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (3 - rank) * raw[i]))
        assert summary[("cmaes", "ars", "openes")[i]]["p_holm"] == pytest.approx(running)
    walls = json.loads((out / "timing.json").read_text())["wall_s_per_condition"]
    assert all(walls[n]["n"] == 3 for n in dist_names(summary)), walls
    assert all(
        "wall_s" not in json.loads(p.read_text()) for p in out.glob("*/trial-*/result.json")
    )
    table = (out / "summary.md").read_text()
    assert "| ARS (evosax) | 3 | 12 |" in table and "| OpenAI-ES (evosax) | 3 | 12 |" in table


def test_a_robustness_variant_is_declared_once_and_runs_as_the_grid_under_its_physics():
    """grid.ROBUSTNESS: `experiment robustness --variant NAME` is kind `all` with the variant's
    settings and the study's scale; each variant's conditions carry its name in their folders,
    as the robustness table finds them; a flag against the variant is refused in one line."""
    import argparse

    from fluidfish_lab.cli.common import UserError
    from fluidfish_lab.cli.experiment import robustness_settings
    from fluidfish_lab.grid import ROBUSTNESS, ROBUSTNESS_SCALE, VARIANT_NAMES

    def request(**given):
        keys = ("kind", "out", "variant", "trials", "generations", "population", "drag_model")
        args = argparse.Namespace(**{k: None for k in keys}, **{v: None for v in VARIANT_NAMES})
        for k, v in given.items():
            setattr(args, k, v)
        return args

    for v in ROBUSTNESS:
        args = request(kind="robustness", variant=v.name)
        robustness_settings(args)
        assert args.kind == "all"
        assert {k: getattr(args, k) for k in ROBUSTNESS_SCALE} == ROBUSTNESS_SCALE
        settings = {k: getattr(args, k) for k in ("drag_model", *VARIANT_NAMES)}
        conds = conditions(
            "all", drag_model=settings.pop("drag_model") or "pressure", engine="mujoco", **settings
        )
        suffix = "" if v.name == "default" else "-" + v.name
        assert all(c.name.endswith(suffix) for c in conds), (v.name, [c.name for c in conds])
        assert len(conds) == 8
    args = request(kind="robustness", variant="wmax24", trials=3)
    robustness_settings(args)
    assert (args.trials, args.max_joint_speed) == (3, 24.0)  # a flag given keeps its value
    with pytest.raises(UserError, match="--max-joint-speed 6 contradicts robustness variant"):
        robustness_settings(request(kind="robustness", variant="wmax24", max_joint_speed=6))
    with pytest.raises(UserError, match="no robustness variant 'nope'; they are default, "):
        robustness_settings(request(kind="robustness", variant="nope"))
    with pytest.raises(UserError, match="--variant names a robustness variant"):
        robustness_settings(request(kind="all", variant="wmax24"))
    listed = subprocess.run(
        [str(FLUIDFISH), "experiment", "--list-variants"], capture_output=True, text=True
    )
    assert listed.stdout.split() == [v.name for v in ROBUSTNESS if not v.made_by]


def test_the_bodies_experiment_compares_each_body_with_the_built_in_fish(tmp_path):
    """`experiment bodies --body A --body B`: the built-in 2-joint fish and each URDF body in
    water, through the trial machinery (folders named by the robots, each trial's result
    recording its body), statistics against the built-in fish (Mann-Whitney, Holm) as scipy
    computes them here from the results, the figure's CSV with every trial, a body trial's bag
    re-simulated exactly from the bag alone; a resume with another body, and --body on the
    topology experiment, are refused in one line."""
    from scipy import stats

    root = Path(__file__).resolve().parents[1] / "bodies"
    bodies = [root / "tapered_fish.urdf", root / "long_tail_fish.urdf"]
    out = tmp_path / "xp"
    cmd = [str(FLUIDFISH), "experiment", "bodies", "--trials", "2", "--generations", "2",
           "--population", "6", "--jobs", "2", "--engine", "mujoco",
           "--out", str(out)]  # fmt: skip
    for b in bodies:
        cmd += ["--body", str(b)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    names = sorted(d.name for d in out.iterdir() if d.is_dir())
    assert names == ["rho998.2-j2", "rho998.2-j2-tapered_fish", "rho998.2-j3-long_tail_fish"]
    result = json.loads(
        (out / "rho998.2-j3-long_tail_fish" / "trial-01" / "result.json").read_text()
    )
    assert result["condition"]["body"] == bodies[1].read_text()
    summary = json.loads((out / "summary.json").read_text())
    base = [
        json.loads((out / "rho998.2-j2" / f"trial-{k:02d}" / "result.json").read_text())[
            "distance"
        ]
        for k in range(2)
    ]
    rows = {r["body"]: r for r in summary["bodies"]["rows"]}
    ps = []
    for name, folder in (("tapered_fish", "rho998.2-j2-tapered_fish"),
                         ("long_tail_fish", "rho998.2-j3-long_tail_fish")):  # fmt: skip
        d = [
            json.loads((out / folder / f"trial-{k:02d}" / "result.json").read_text())["distance"]
            for k in range(2)
        ]
        test = stats.mannwhitneyu(d, base, alternative="two-sided")
        assert rows[name]["U"] == test.statistic and rows[name]["p"] == pytest.approx(test.pvalue)
        ps.append(test.pvalue)
    assert rows["tapered_fish"]["p_holm"] == pytest.approx(min(1.0, 2 * min(ps)))
    assert "## Bodies" in (out / "summary.md").read_text()
    a = subprocess.run(
        [str(FLUIDFISH), "analyze", str(out), "--out", str(tmp_path / "fig")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert a.returncode == 0, a.stderr
    csv_rows = (tmp_path / "fig" / "fig_bodies.csv").read_text().splitlines()
    assert csv_rows[0] == "body,joints,trial,distance_m" and len(csv_rows) == 1 + 6
    r = subprocess.run(
        [str(FLUIDFISH), "replay", str(out / "rho998.2-j2-tapered_fish" / "trial-00" / "bag"),
         "--resimulate"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["max_deviation"] == 0.0
    other = subprocess.run(
        [*cmd[:-4], "--body", str(bodies[0]), "--resume"], capture_output=True, text=True,
        timeout=120,
    )  # fmt: skip
    assert other.returncode == 2 and "only --trials may grow" in other.stderr
    assert "(the URDF of body tapered_fish)" in other.stderr and "<?xml" not in other.stderr
    topo = subprocess.run(
        [str(FLUIDFISH), "experiment", "topology", "--body", str(bodies[0]), "--out",
         str(tmp_path / "t")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    lines = topo.stderr.strip().splitlines()
    assert topo.returncode == 2 and len(lines) == 1, topo.stderr
    assert "--body is for the bodies and density experiments, not topology" in lines[0]
