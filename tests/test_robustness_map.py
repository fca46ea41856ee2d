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
