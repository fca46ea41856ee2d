"""REPLICATION.md is rendered from the experiments' summaries: the committed file is the rendering
of the committed summaries, its verdicts follow the data by the stated rules, and the run's
timing is computed as stated. No ROS, no physics."""

from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fluidfish_lab.analysis import report
from fluidfish_lab.analysis.replication import run_facts
from fluidfish_lab.analysis.summary import run_timing

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "replication"
TEMPLATE = DOCS / "REPLICATION.template.md"


@pytest.fixture(scope="module")
def summaries():
    return report.load_summaries(DOCS)


def test_the_committed_replication_md_is_the_rendering_of_the_committed_summaries():
    assert (ROOT / "REPLICATION.md").read_text() == report.render(DOCS, TEMPLATE), (
        "REPLICATION.md differs from its rendering: edit the template and run `make "
        "replication-md`"
    )


def test_every_template_field_is_filled_and_no_brace_is_left(summaries):
    text = report.render(DOCS, TEMPLATE)
    assert "{" not in text.replace("{md,json}", "") and "}" not in text.replace("{md,json}", "")
    assert text.count("— **") == 9  # a verdict per claim (1-8), and the torque study's on claim 5


def test_verdict_rule():
    assert report.verdict([True, True]) == "holds"
    assert report.verdict([True, False]) == "partly holds"
    assert report.verdict([False, False]) == "does not hold"
    assert report.verdict([]) == "does not hold"


def test_claim_1_verdict_follows_the_correlation_and_the_medians(summaries):
    s = copy.deepcopy(summaries)
    assert report.values(s)["c1_verdict"] == "holds"
    s["full"]["claims"]["1"]["spearman_rho"] = 0.4
    assert report.values(s)["c1_verdict"] == "partly holds"  # medians still monotone
    c = s["full"]["conditions"]
    c["rho400-j2"]["distance"]["median"], c["rho600-j2"]["distance"]["median"] = 0.1, 0.2
    v = report.values(s)
    assert v["c1_verdict"] == "does not hold" and v["c1_monotone"].startswith("Not monotone")


def test_claim_5_verdict_follows_the_holm_corrected_tests(summaries):
    s = copy.deepcopy(summaries)
    tests = {(t["a"], t["b"]): t for t in s["full"]["claims"]["5"]}
    tests[(2, 5)].update(rank_biserial=0.8, p_holm=0.01)  # 2 joints significantly farther than 5
    tests[(3, 2)].update(rank_biserial=0.8, p_holm=0.01)
    v = report.values(s)
    assert (v["c5_3v2"], v["c5_5v2"], v["c5_verdict"]) == ("holds", "holds", "holds")
    tests[(3, 2)]["p_holm"] = 0.2
    v = report.values(s)
    assert v["c5_3v2"] == "is not significant" and v["c5_verdict"] == "partly holds"
    tests[(2, 5)].update(rank_biserial=-0.8, p_holm=0.01)
    v = report.values(s)
    assert v["c5_5v2"].startswith("does not hold") and v["c5_verdict"] == "does not hold"


def test_claim_3_verdict_needs_every_joint_faster_unbending(summaries):
    s = copy.deepcopy(summaries)
    s["full"]["claims"]["3"]["unbend_over_bend"][0]["median"] = 0.9
    assert report.values(s)["c3_verdict"] == "partly holds"
    s["full"]["claims"]["3"]["share_unbend_faster"][1] = 0.4
    assert report.values(s)["c3_verdict"] == "does not hold"


def test_claim_7_verdict_follows_the_paired_tests(summaries):
    """A part holds when its Wilcoxon p is below 0.05 and more trials move the claimed way."""
    s = copy.deepcopy(summaries)
    seven = s["text"]["claims"]["7"]
    for fluid in ("1.2", "998.2"):
        seven[fluid]["distance"].update(p=0.001, share_mid_less=0.9, share_mid_greater=0.0)
    seven["1.2"]["frequency_hz"].update(p=0.001, share_mid_greater=0.8, share_mid_less=0.1)
    assert report.values(s)["c7_verdict"] == "holds"
    seven["1.2"]["frequency_hz"]["p"] = 0.2
    v = report.values(s)
    assert v["c7_verdict"] == "partly holds"
    assert "air: the mid-run elite oscillates faster: does not hold" in v["c7_parts"]
    seven["998.2"]["distance"].update(share_mid_less=0.1, share_mid_greater=0.8)  # farther
    seven["1.2"]["distance"]["p"] = 0.5
    assert report.values(s)["c7_verdict"] == "does not hold"


def test_the_robustness_table_marks_what_differs_from_the_default(summaries):
    """A row's verdict in bold where it differs from the default row's, naming the failing
    parts; a variant still running is said to be."""
    s = copy.deepcopy(summaries)
    default = copy.deepcopy(s["full"])
    default["run"]["trials_planned"] = default["run"]["trials_finished"]
    variant = copy.deepcopy(default)
    variant["claims"]["1"]["spearman_rho"] = 0.3
    for name in s["robustness"]:  # only these two complete, whatever has been run since
        s["robustness"][name]["summary"] = None
    s["robustness"]["default"]["summary"] = default
    s["robustness"]["wmax24"]["summary"] = variant
    table = report.values(s)["robust_table"].splitlines()
    row = next(r for r in table if "robustness-wmax24" in r)
    assert "**partly holds (not: ρ < 0 significantly)**" in row
    base = next(r for r in table if "robustness-default" in r)
    assert "**" not in base and base.count("holds") >= 5
    assert "not yet complete (0 trials)" in next(r for r in table if "robustness-hz120" in r)
    # Claim by claim: the changed verdict named with its variant and figure, the rest the same.
    claims = report.values(s)["robust_claims"].splitlines()
    one = next(c for c in claims if c.startswith("- **Claim 1**"))
    assert "changed under joint speed cap 24 rad/s (default 12): partly holds (not: ρ < 0" in one
    assert "(docs/replication/robustness/wmax24/fig09_position.png)" in one
    two = next(c for c in claims if c.startswith("- **Claim 2**"))
    assert "joint speed cap 24 rad/s" in two.split("changed under")[0]
    assert two.endswith("changed under none.")
    assert "control at 120 Hz (default 60)" in claims[-1] and "Not yet complete" in claims[-1]


def test_the_robustness_table_by_the_rules_marks_changes_and_says_what_is_not_measured(summaries):
    """RULES.md's robustness table: a variant's verdict in bold where it differs from the
    default row's, naming the parts that do not hold with their conditions; claim 4 on 4a; a
    variant without rules.json said to need its genomes; its Strouhal numbers beside it."""
    s = copy.deepcopy(summaries)
    default = {
        "trials": {"rho1.2-j2": 10, "rho998.2-j2": 10},
        "claims": {
            "1": {"verdict": "holds", "parts": [_part("1", "2 joints", "holds")]},
            "4": {
                "verdict": "holds",
                "scope": "4a only",
                "parts": [_part("4a best distance rises", "rho1.2-j2", "holds")],
            },
        },
        "swimming": {
            "rho1.2-j2": {"strouhal": 1.25, "stride_body_lengths": 0.08},
            "rho998.2-j2": {"strouhal": 1.4, "stride_body_lengths": 0.16},
        },
    }
    variant = copy.deepcopy(default)
    variant["claims"]["1"] = {
        "verdict": "partly holds",
        "parts": [
            _part("2c tail larger", "rho1.2-j2", "none"),
            _part("2c tail larger", "rho200-j2", "none"),
            _part("2a periodic", "rho1.2-j2", "holds"),
        ],
    }
    for name in s["robustness"]:
        s["robustness"][name]["rules"] = None
    s["robustness"]["default"]["rules"] = default
    s["robustness"]["wmax24"]["rules"] = variant
    v = report.values(s)
    table = v["robust_rules_table"].splitlines()
    row = next(r for r in table if "robustness-rules-wmax24" in r)
    assert (
        "| 20 ([rules.md](docs/replication/robustness/wmax24/rules.md)) | **partly holds (not: "
        in row
    )
    assert "**partly holds (not: 2c tail larger in rho1.2-j2, rho200-j2: none)** |" in row
    assert "| holds, on 4a |" in row and "| 1.40 | 0.160 | 1.25–1.40 |" in row
    base = next(r for r in table if "robustness-rules-default" in r)
    assert "**" not in base
    hz = next(r for r in table if r.startswith("| control at 120 Hz"))
    assert "not yet measured again" in hz and "`make robustness-hz120`" in hz
    claims = v["robust_rules_claims"].splitlines()
    one = next(c for c in claims if c.startswith("- **Claim 1**"))
    assert "changed under joint speed cap 24 rad/s (default 12): partly holds (not: 2c" in one
    assert "the same under 1 of 1 variants measured again" in claims[1]  # claim 2: both "–"
    assert "Not yet measured again, so not counted: " in claims[-1]
    # Before the default row is judged nothing can be compared.
    s["robustness"]["default"]["rules"] = None
    assert report.values(s)["robust_rules_claims"].startswith("The default row is not measured")


def test_the_optimisers_reading_follows_their_tests_and_their_progress(summaries):
    """The optimisers' sentences: ranked by median distance, significance after Holm in either
    direction, the partial state with the smallest p its trial counts allow, and PPO's fish
    when it does not swim."""
    s = copy.deepcopy(summaries)
    rows = s["optimisers"]["summary"]["optimisers"]
    plan = s["optimisers"]["plan"]
    text = report.values(s)["opt_reading"]
    assert text.startswith("By median final distance: RCGA (the paper's), ")
    assert "Partial" not in text and "PPO not run yet" not in text
    rows["cmaes"].update(p_holm=0.01, rank_biserial=0.5)
    for a in ("ars", "openes", "ppo"):
        rows[a]["p_holm"] = 0.5
    text = report.values(s)["opt_reading"]
    assert "Significantly farther than the RCGA: CMA-ES (pycma)." in text
    assert "less far" not in text
    rows["cmaes"]["p_holm"] = 0.5
    assert "No optimiser differs significantly from the RCGA." in report.values(s)["opt_reading"]
    # PPO's deterministic fish hardly moving: said, with the numbers it rests on.
    rows["ppo"]["distance"]["median"] = 0.001
    assert (
        "PPO's final fish (its deterministic policy, the mean action) swims 1.0 mm"
        in (report.values(s)["opt_reading"])
    )
    # Partial: 3 PPO trials against the RCGA's: the smallest two-sided p is 2 / C(n+m, n).
    rows["ppo"]["trials"] = 3
    n = rows["rcga"]["trials"]
    floor = min(
        2 / math.comb(r["trials"] + n, r["trials"]) for a, r in rows.items() if a != "rcga"
    )
    text = report.values(s)["opt_reading"]
    assert text.startswith("**Partial**: RCGA ") and f"of {plan['trials']} trials so far" in text
    assert (
        f"can give is {floor:.2g} ({4 * floor:.2g} after Holm's correction over the 4 tests)"
        in (text)
    )
    del rows["ppo"]
    assert report.values(s)["opt_reading"].endswith("PPO not run yet (`make optimisers-ppo`).")


def test_the_baselines_say_which_is_better_and_what_was_not_run(summaries):
    s = copy.deepcopy(summaries)
    rc = s["reduced"]["conditions"]
    v = report.values(s)
    assert v["b_cmaes"].endswith(
        "The paper's GA is slightly better on this problem at this budget."
    )
    assert v["b_gaits"].startswith("the evolved fish beat the best of the 35 sine gaits in every")
    rc["rho998.2-j2-cmaes"]["fitness"]["median"] = 1e3
    rc["rho998.2-j3"]["distance"]["median"] = 0.0  # the 3-joint fish loses to its sine gait
    v = report.values(s)
    assert v["b_cmaes"].endswith("CMA-ES is at least as good on this problem at this budget.")
    scored = sum(1 for n, c in rc.items() if "best_sine_gait" in c and not n.endswith("-paper"))
    assert f"in {scored - 1} of {scored} conditions (3 joints 0.000 vs 0.341" in v["b_gaits"]
    del rc["rho998.2-j2-cmaes"], rc["rho998.2-j2-paper"]
    v = report.values(s)
    assert v["b_cmaes"] == v["b_paper"] == "not run"


def _part(part: str, condition: str, outcome: str) -> dict:
    return {"part": part, "condition": condition, "outcome": outcome, "n": 10, "effect": 0.0}


def test_the_limit_sweeps_put_each_variants_measures_side_by_side(summaries):
    """A complete variant's row: its medians in air, at 200 kg/m^3 and in water, rho, the front
    joint's frequencies and the shares; a variant with trials still to run is said to be."""
    s = copy.deepcopy(summaries)
    cap = copy.deepcopy(s["full"])
    cap["run"]["trials_planned"] = cap["run"]["trials_finished"]
    c = cap["conditions"]
    c["rho1.2-j2"]["distance"]["median"] = 0.4354
    c["rho200-j2"]["distance"]["median"] = 0.4226
    c["rho998.2-j2"]["distance"]["median"] = 0.3291
    c["rho1.2-j2"]["frequency_hz"][0]["median"] = 3.164
    c["rho998.2-j2"]["frequency_hz"][0]["median"] = 1.9
    cap["claims"]["1"]["spearman_rho"] = -0.9771
    cap["claims"]["2"]["share_tail_larger"] = 0.3
    cap["claims"]["3"]["share_unbend_faster"] = [0.9833, 0.4333]
    s["robustness"]["wmax6"]["summary"] = cap
    running = copy.deepcopy(cap)
    running["run"]["trials_finished"] = 7
    s["robustness"]["wmax1000"]["summary"] = running
    rows = report.values(s)["robust_limits"].splitlines()
    assert (
        "| speed cap 6 rad/s | 0.435 | 0.423 | 0.329 | -0.977 | 3.16 / 1.90 | 30% | 98% / 43% |"
        in rows
    )
    assert "| no speed cap (1000 rad/s) | not yet complete (7 trials) | | | | | | |" in rows
    assert len(rows) == 2 + len(report.ROBUST_LIMITS)


def test_grid_projection_against_the_goal(summaries):
    s = copy.deepcopy(summaries)
    s["full"]["run"]["trials_planned"] = 240
    s["full_timing"]["trials_per_hour"] = 120.0
    v = report.values(s)
    assert (
        v["full_projection"] == "2.0" and v["full_goal_met"] == "**not met**"
    )  # 2.0 h is not < 2 h
    s["full_timing"]["trials_per_hour"] = 121.0
    assert report.values(s)["full_goal_met"] == "met"


def test_the_runs_fields_say_how_far_it_is_and_how_long_it_ran(summaries):
    s = copy.deepcopy(summaries)
    s["full"]["run"]["trials_finished"] = 200
    s["full_timing"].update(running_s=3 * 3600 + 59.6 * 60, stops=1, fish_steps_per_s=123456.7)
    v = report.values(s)
    assert v["full_status"] == "200 of 240 trials"
    assert v["full_status_long"].startswith("200 of the 240 trials are finished (30-30 a")
    assert v["full_running"] == "4 h 00 min" and v["full_fish_steps"] == "123 457"
    assert v["full_stops"] == ", not counting 1 stop of the run in between"
    s["full_timing"]["stops"] = 3
    assert "3 stops of the run" in report.values(s)["full_stops"]
    s["full_timing"]["stops"] = 0
    assert report.values(s)["full_stops"] == ""
    # The torque study: still running, and its two rules' halves.
    s["torque"]["run"]["trials_finished"] = 7
    v = report.values(s)
    assert v["t_scale"].endswith(", 7 of 30 trials finished")
    assert v["t_both"].startswith("Neither rule gives both halves of claim 5")


def test_run_facts_count_running_time_without_the_stops(tmp_path):
    """Four trials finishing at 0, 60, 120 s, then 3000 s later (the run was stopped) and 60 s
    after
    that: the gaps are 60, 60, 2880, 60 s; 2880 > max(600, 5 x 60) is a stop, so 180 s of running
    for 4 trials after the first: 80 trials an hour, and 4/5 of 5 x (2 x 3 x 300) fish steps in
    180 s."""
    (tmp_path / "experiment.json").write_text(
        json.dumps({"kind": "density", "trials": 2, "densities": [1.2, 998.2]})
    )
    t0 = 1_700_000_000
    for k, t in enumerate((0, 60, 120, 3120, 3180)):
        folder = tmp_path / f"rho{(1.2, 998.2)[k % 2]:g}-j2" / f"trial-{k:02d}"
        folder.mkdir(parents=True)
        path = folder / "result.json"
        path.write_text(
            json.dumps({"name": folder.parent.name, "trial": k, "generations": 2, "population": 3})
        )
        os.utime(path, (t0 + t, t0 + t))
    f = run_facts(tmp_path)
    assert (f["trials_planned"], f["trials_finished"]) == (4, 5)
    f = run_timing(tmp_path)
    assert (f["trials"], f["stops"]) == (5, 1)
    assert f["running_s"] == pytest.approx(180.0)
    assert f["trials_per_hour"] == pytest.approx(80.0)
    assert f["fish_steps_per_s"] == pytest.approx(
        4 * 2 * 3 * 300 / 180
    )  # the trials after the first


def test_the_plan_of_a_variant_on_mujoco_is_read_back_under_its_engine(tmp_path):
    """An experiment of MuJoCo's own drag model, or of added mass, is planned on the MuJoCo
    engine; its report plans the grid again from experiment.json under that engine (on
    PyBullet neither exists, and the report once refused its own experiment)."""
    for physics in ({"drag_model": "mujoco-box"}, {"added_mass": 1.0}):
        plan = {"kind": "density", "trials": 2, "densities": [998.2, 1.2], "engine": "mujoco"}
        (tmp_path / "experiment.json").write_text(json.dumps({**plan, **physics}))
        f = run_facts(tmp_path, results={})
        assert (f["conditions_planned"], f["trials_planned"]) == (2, 4)


def test_report_command_errors_are_one_line(tmp_path):
    def run(*args):
        return subprocess.run(
            [str(Path(sys.prefix) / "bin" / "fluidfish"), "report", *args],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=120,
        )

    p = run("--docs", str(tmp_path), "--out", str(tmp_path / "R.md"))
    assert (
        p.returncode == 2 and p.stderr.count("\n") == 1 and "summary.json is missing" in p.stderr
    )
    stale = tmp_path / "stale.md"
    stale.write_text("# old numbers\n")
    p = run("--check", "--out", str(stale))
    assert p.returncode == 2 and "not what its template and summaries give" in p.stderr
    assert stale.read_text() == "# old numbers\n"  # --check never writes
    p = run("--out", str(tmp_path / "R.md"))
    assert p.returncode == 0 and (tmp_path / "R.md").read_text() == report.render(DOCS, TEMPLATE)


def test_the_prose_templates_say_what_their_records_hold_and_refuse_a_missing_field():
    """The judged sections are Jinja2 templates over records (analysis/report/prose.py): the
    limits table from rows written here by hand, the density sentence from its torques, and a
    record without a field the template names is an error, never an empty cell."""
    import jinja2

    from fluidfish_lab.analysis.report.prose import render

    row = {
        "torque": 0.01,
        "cap": 12.0,
        "trials": 10,
        "claim1": "holds",
        "claim2": 3,
        "claim3": 6,
        "cells": 6,
        "air": 0.8041,
        "water": 0.3726,
    }
    density = {
        "held": [{"torque": 0.01, "pi_water": 0.0123, "pi_air": 10.2}],
        "not_held": [],
    }
    text = render("limits.md.j2", judged={"rows": [row]}, rows=[row], density=density)
    lines = text.splitlines()
    assert lines[2] == "| 0.01 | 12 | 10 | holds | 3 of 6 | 6 of 6 | 0.804 / 0.373 |"
    assert "claim 1 holds at 0.01 N m (Π 0.012 in water to 10 in air) and not at no torque" in text
    assert not text.endswith("\n")
    from fluidfish_lab.analysis.report.prose import sig2

    assert [sig2(x) for x in (4.6e-6, 0.00386, 3.86, 115.8, 3861.0)] == [
        "4.6e-06",
        "0.0039",
        "3.9",
        "120",
        "3900",
    ]
    assert render("limits.md.j2", judged=None) == "Not yet run (`make replication-limits`)."
    del row["claim2"]
    with pytest.raises(jinja2.UndefinedError, match="claim2"):
        render("limits.md.j2", judged={"rows": [row]}, rows=[row], density=None)


def test_the_claims_templates_say_each_case_the_data_can_have():
    """The branches of claims.md.j2 that the committed data does not reach, each said as the
    report would say it: a lag not positive in some fluid, a tail larger only from a density
    on or nowhere, a fish that does not oscillate, a 5-joint wave front to back, no air trial,
    a sine gait that beats the evolved fish."""
    from fluidfish_lab.analysis.report.prose import macro

    def m(name, *args):
        return macro("claims.md.j2", name, *args)

    assert m("c2_wave_fluids", {"1.2": -0.1, "200": 0.2, "998.2": 0.3}) == (
        "the median lag is positive in 200 kg/m³ and 998.2 kg/m³"
    )
    assert m("c2_tail_fluids", [("1.2", 0.9), ("998.2", 1.2)], "998.2", "1.2") == (
        "the median tail/front ratio is above 1 only from 998.2 kg/m³ on (1.2: 0.900, 998.2: "
        "1.200)"
    )
    assert m("c2_tail_fluids", [("1.2", 0.9)], None, "1.2").startswith(
        "the median tail/front ratio is not above 1 even in water"
    )
    assert m("c2_periodic", [{"q1": 0, "median": 1}]).startswith("Not every evolved fish")
    assert m("c2_j5", {"median": 0.1, "q1": -0.1, "q3": 0.2}, False) == (
        "The 5-joint fish's lag from the first to the last joint is +0.100 s median [−0.100, "
        "+0.200]: its wave runs front to back too."
    )
    assert m("c2_j5", None, False) == "" and m("c1_air_gait", None) == "(no air trials)"
    assert m("c1_gait_gain", [0.1, -0.2, 0.3]) == (
        "the evolved fish beat the best sine gait in 2 of 3 fluids"
    )


def test_the_paper_beside_says_how_each_verdict_fares_under_the_other_physics(summaries):
    """The paper-beside table's last column: per claim, the default row's verdict by RULES.md,
    how many variants give the same, which give another, how many of the same fail in other
    parts, and which are not yet measured."""
    s = copy.deepcopy(summaries)

    def judged(verdict, failing):
        parts = [_part(p, c, "none") for p, c in failing] or [_part("1", "all", "holds")]
        return {
            "claims": {"5": {"verdict": verdict, "parts": parts}},
            "swimming": {},
            "trials": {},
        }

    for name in s["robustness"]:
        s["robustness"][name]["rules"] = None
    s["robustness"]["default"]["rules"] = judged("partly holds", [("5b", "water")])
    s["robustness"]["wmax24"]["rules"] = judged("partly holds", [("5b", "water")])
    s["robustness"]["hz120"]["rules"] = judged("partly holds", [("5a", "water")])  # other half
    s["robustness"]["wmax6"]["rules"] = judged("holds", [])
    row = next(r for r in report.values(s)["paper_beside"].splitlines() if r.startswith("| 5 |"))
    last = row.rstrip(" |").rsplit(" | ", 1)[1]
    assert last.startswith("partly holds: the same under 2 of 3; holds under joint speed cap 6")
    assert "; 1 of the 2 fails in other parts or conditions" in last
    assert "(not yet measured: MuJoCo's inertia-box fluid model, " in last
    # Every variant measured and the same everywhere: no pending list, nothing moved.
    for name in s["robustness"]:
        s["robustness"][name]["rules"] = judged("partly holds", [("5b", "water")])
    row = next(r for r in report.values(s)["paper_beside"].splitlines() if r.startswith("| 5 |"))
    assert row.endswith(
        f"| partly holds: the same under {len(s['robustness']) - 1} of "
        f"{len(s['robustness']) - 1} |"
    )
    # Without the default row nothing is compared.
    s["robustness"]["default"]["rules"] = None
    row = next(r for r in report.values(s)["paper_beside"].splitlines() if r.startswith("| 5 |"))
    assert row.endswith("| not yet measured |")
