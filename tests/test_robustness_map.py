"""The robustness study's verdict map (analysis/robustness_map.py): its table says each
variant's verdict per claim as its rules.json does, and its picture is coloured by them. No ROS,
no physics."""

from __future__ import annotations

import csv
import json

import numpy as np

from fluidfish_lab.analysis import robustness_map
from fluidfish_lab.analysis.limits import VERDICT_COLOURS
from fluidfish_lab.grid import ROBUSTNESS


def _rules(folder, name, verdicts):
    (folder / name).mkdir(parents=True)
    claims = {k: {"verdict": v, "parts": []} for k, v in verdicts.items()}
    (folder / name / "rules.json").write_text(json.dumps({"claims": claims}))


def _pixels(png, colour: str) -> int:
    """How many pixels of `png` are `colour` (the legend has a small patch of each)."""
    import matplotlib.image

    rgb = matplotlib.image.imread(png)[..., :3]
    want = np.array([int(colour[i : i + 2], 16) / 255 for i in (1, 3, 5)])
    return int((np.abs(rgb - want).max(axis=-1) < 0.02).sum())


def test_the_map_says_each_variants_verdicts_and_colours_them(tmp_path):
    every = dict.fromkeys(robustness_map.CLAIMS, "holds")
    _rules(tmp_path, "default", every | {"5": "partly holds", "7": "does not hold"})
    _rules(tmp_path, "wmax24", every | {"3": "contradicted"})
    png, table = robustness_map.write_map(tmp_path)
    with open(table, newline="") as fh:
        rows = {(r["variant"], r["claim"]): r["verdict"] for r in csv.DictReader(fh)}
    assert len(rows) == len(ROBUSTNESS) * 8
    assert rows[("default", "5")] == "partly holds" and rows[("default", "1")] == "holds"
    assert rows[("wmax24", "3")] == "contradicted"
    assert rows[("hz120", "1")] == "not yet measured again"  # no rules.json
    counts = {v: _pixels(png, c) for v, c in VERDICT_COLOURS.items()}
    # Without the contradicted claim, the partial ones and the one that does not hold, their
    # colours are the legend's patches alone: a cell is about five patches.
    _rules(tmp_path / "again", "default", every)
    png, _ = robustness_map.write_map(tmp_path / "again")
    legend = {v: _pixels(png, c) for v, c in VERDICT_COLOURS.items()}
    for verdict in ("contradicted", "does not hold"):  # one cell each
        assert counts[verdict] > 3 * legend[verdict] > 0
    assert counts["partly holds"] > 3 * legend["partly holds"]  # one cell
    assert counts["holds"] > 10 * counts["contradicted"] > 0  # 14 cells against 1


def test_a_claim_the_grid_cannot_judge_is_a_dash_and_a_bad_folder_is_refused(tmp_path, capsys):
    _rules(tmp_path, "default", {"1": "holds"})
    _, table = robustness_map.write_map(tmp_path)
    with open(table, newline="") as fh:
        rows = {(r["variant"], r["claim"]): r["verdict"] for r in csv.DictReader(fh)}
    assert rows[("default", "2")] == "–"
    assert robustness_map.main([str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert "is not a folder" in err and err.count("\n") == 1


def _part(part, condition, outcome):
    return {"part": part, "condition": condition, "outcome": outcome}


def test_a_joint_is_named_front_middle_or_tail_by_its_fish():
    col = robustness_map.part_column
    assert col("3 unbending faster, joint 1", "rho1.2-j2") == "3 unbending, front"
    assert col("3 unbending faster, joint 2", "rho1.2-j2") == "3 unbending, tail"
    assert col("3 unbending faster, joint 2", "rho998.2-j3") == "3 unbending, middle"
    assert col("3 unbending faster, joint 3", "rho998.2-j3") == "3 unbending, tail"
    assert col("3 unbending faster, joint 4", "rho998.2-j5") == "3 unbending, middle"
    assert col("2c tail larger", "rho1.2-j2") == "2c tail larger"


def test_a_parts_colour_follows_rules_section_5():
    pv = robustness_map.part_verdict
    assert pv(["holds"] * 6) == "holds"
    assert pv(["holds", "none", "contradicted"]) == "partly holds"
    assert pv(["none", "contradicted"]) == "contradicted"  # none holds, one contradicted
    assert pv(["none", "none"]) == "does not hold"


def test_the_parts_map_counts_each_parts_conditions_per_variant(tmp_path):
    parts = [
        _part("2c tail larger", f"rho{r}-j2", o)
        for r, o in (("1.2", "none"), ("200", "none"), ("998.2", "holds"))
    ]
    three = [_part(f"3 unbending faster, joint {j}", "rho998.2-j3", "holds") for j in (1, 2, 3)]
    five = [_part(f"3 unbending faster, joint {j}", "rho998.2-j5", "none") for j in range(1, 6)]
    claims = {
        "2": {"verdict": "partly holds", "parts": parts},
        "5": {"verdict": "contradicted", "parts": [_part("5b", "water", "contradicted")]},
        "8": {"verdict": "partly holds", "parts": three + five},
    }
    (tmp_path / "default").mkdir()
    (tmp_path / "default" / "rules.json").write_text(json.dumps({"claims": claims}))
    png, table = robustness_map.write_parts_map(tmp_path)
    with open(table, newline="") as fh:
        rows = {(r["variant"], r["claim"], r["part"]): r for r in csv.DictReader(fh)}
    tail = rows[("default", "2", "2c tail larger")]
    assert (tail["conditions"], tail["holds"], tail["none"], tail["contradicted"]) == (
        "3",
        "1",
        "2",
        "0",
    )
    middle = rows[("default", "8", "3 unbending, middle")]  # joint 2 of 3; joints 2-4 of 5
    assert (middle["conditions"], middle["holds"], middle["none"]) == ("4", "1", "3")
    front = rows[("default", "8", "3 unbending, front")]
    assert (front["conditions"], front["holds"]) == ("2", "1")
    assert rows[("hz120", "2", "2c tail larger")]["conditions"] == "not yet measured again"
    # the one contradicted part is the only red cell besides the legend's patch
    red = _pixels(png, VERDICT_COLOURS["contradicted"])
    claims["5"]["parts"][0]["outcome"] = "holds"
    (tmp_path / "default" / "rules.json").write_text(json.dumps({"claims": claims}))
    png, _ = robustness_map.write_parts_map(tmp_path)
    assert red > 3 * _pixels(png, VERDICT_COLOURS["contradicted"]) > 0
