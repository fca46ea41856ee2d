"""The robustness study's verdicts by docs/replication/RULES.md in one picture: a row per
variant of the physics (grid.ROBUSTNESS's order), a column per claim, each cell coloured by the
claim's verdict in that variant's rules.json (`make robustness-rules-NAME`), a variant not yet
measured again left blank and said so. Written with its table as fig_rules.png and
fig_rules.csv into docs/replication/robustness/; beside it the same rows part by part
(fig_rules_parts.png and .csv): a column per part of a claim (RULES section 2), each cell the
share of the conditions in which the part holds, so that what fails under each variant shows.

    python -m fluidfish_lab.analysis.robustness_map [ROBUSTNESS_FOLDER]   (make robustness-map)
"""

from __future__ import annotations

import csv
import json
import re
import sys
from pathlib import Path

from ..grid import ROBUSTNESS
from .limits import VERDICT_COLOURS, verdict_legend

__all__ = [
    "load_verdicts",
    "load_parts",
    "part_column",
    "part_verdict",
    "write_map",
    "write_parts_map",
    "CLAIMS",
    "FIGURE",
    "TABLE",
    "PARTS_FIGURE",
    "PARTS_TABLE",
]

CLAIMS = tuple("12345678")
FIGURE, TABLE = "fig_rules.png", "fig_rules.csv"
PARTS_FIGURE, PARTS_TABLE = "fig_rules_parts.png", "fig_rules_parts.csv"
#: A part's outcomes in one condition (RULES section 5).
OUTCOMES = ("holds", "none", "contradicted")
#: The figure's verdicts: RULES section 5's, the first word of a cell.
VERDICTS = tuple(VERDICT_COLOURS)


def load_verdicts(folder: Path) -> list[tuple[str, str, dict | None]]:
    """[(variant name, its label, {claim: verdict} or None while it has no rules.json)], in
    grid.ROBUSTNESS's order."""
    out = []
    for v in ROBUSTNESS:
        path = Path(folder) / v.name / "rules.json"
        judged = json.loads(path.read_text()) if path.is_file() else None
        claims = (
            {k: c["verdict"] for k, c in judged["claims"].items() if c["verdict"] in VERDICTS}
            if judged
            else None
        )
        out.append((v.name, v.label, claims))
    return out


def part_column(part: str, condition: str) -> str:
    """The parts map's column of a part judged in `condition`: the part's own name, its joint
    named front or tail ("3 unbending faster, joint 2" of a 2-joint fish is "3 unbending,
    tail"), and the joints between the end ones taken together ("3 unbending, middle", claim
    8's 3- and 5-joint fish)."""
    m = re.fullmatch(r"3 unbending faster, joint (\d+)", part)
    if not m:
        return part
    joint = int(m.group(1))
    joints = re.search(r"-j(\d+)", condition)
    n = int(joints.group(1)) if joints else 2
    where = "front" if joint == 1 else "tail" if joint == n else "middle"
    return f"3 unbending, {where}"


def part_verdict(outcomes: list[str]) -> str:
    """A column's colour from its conditions' outcomes, by RULES section 5's words: holds in
    every one; contradicted where it holds in none and is contradicted in one at least; does not
    hold where it holds in none; partly holds otherwise."""
    held = outcomes.count("holds")
    if held == len(outcomes):
        return "holds"
    if held:
        return "partly holds"
    return "contradicted" if "contradicted" in outcomes else "does not hold"


def load_parts(folder: Path) -> tuple[list[tuple[str, str]], list[tuple[str, str, dict | None]]]:
    """The parts map's columns [(claim, column)] in claim order, and its rows [(variant name,
    label, {(claim, column): [outcome of each condition]} or None while it has no
    rules.json)], in grid.ROBUSTNESS's order."""
    columns: list[tuple[str, str]] = []
    rows = []
    for v in ROBUSTNESS:
        path = Path(folder) / v.name / "rules.json"
        if not path.is_file():
            rows.append((v.name, v.label, None))
            continue
        cells: dict[tuple[str, str], list[str]] = {}
        for claim, judged in json.loads(path.read_text())["claims"].items():
            for p in judged["parts"]:
                key = (claim, part_column(p["part"], p["condition"]))
                cells.setdefault(key, []).append(p["outcome"])
                if key not in columns:
                    columns.append(key)
        rows.append((v.name, v.label, cells))
    columns.sort(key=lambda key: key[0])  # stable: each claim's parts in RULES' order
    return columns, rows


def write_parts_map(folder: Path) -> list[Path]:
    """fig_rules_parts.csv (variant, claim, part, conditions, holds, none, contradicted) and
    fig_rules_parts.png, into `folder`: a row a variant, a column a part, each cell coloured by
    `part_verdict` and marked with the conditions where the part holds of those judged."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    columns, rows = load_parts(folder)
    with open(folder / PARTS_TABLE, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["variant", "claim", "part", "conditions", *OUTCOMES])
        for name, _, cells in rows:
            for claim, column in columns:
                got = (cells or {}).get((claim, column))
                counts = [got.count(o) for o in OUTCOMES] if got else ["", "", ""]
                n = len(got) if got else ("not yet measured again" if cells is None else 0)
                w.writerow([name, claim, column, n, *counts])
    fig, ax = plt.subplots(figsize=(15, 2.4 + 0.45 * len(rows)))
    for i, (_, _, cells) in enumerate(rows):
        for j, key in enumerate(columns):
            got = (cells or {}).get(key)
            if not got:
                continue
            ax.add_patch(
                plt.Rectangle((j, i), 1, 1, color=VERDICT_COLOURS[part_verdict(got)], ec="white")
            )
            ax.text(
                j + 0.5,
                i + 0.5,
                f"{got.count('holds')}/{len(got)}",
                ha="center",
                va="center",
                fontsize=7,
                color="white",
            )
        if cells is None:
            ax.text(
                len(columns) / 2,
                i + 0.5,
                "not yet measured again",
                ha="center",
                va="center",
                fontsize=8,
                bbox={"facecolor": "white", "edgecolor": "none"},
                zorder=5,
            )
    for j in range(1, len(columns)):  # a line between the claims
        if columns[j][0] != columns[j - 1][0]:
            ax.axvline(j, color="black", lw=1.2)
    ax.set_xlim(0, len(columns))
    ax.set_ylim(len(rows), 0)
    ax.set_xticks(
        [j + 0.5 for j in range(len(columns))],
        [
            f"claim {c}: {name}" if c == "8" and not name.startswith("8") else name
            for c, name in columns
        ],
        rotation=60,
        ha="right",
        fontsize=7,
    )
    ax.set_yticks([i + 0.5 for i in range(len(rows))], [label for _, label, _ in rows], fontsize=7)
    title = (
        "Each part of each claim by RULES.md under each variant: the conditions where it holds,"
        " of those judged\n(a part judged per fluid counts its fluids; claim 8's parts 2 and 3"
        " count the 3- and 5-joint fish, and their joints)"
    )
    _finish(fig, ax, title, 0.05, folder / PARTS_FIGURE)
    return [folder / PARTS_FIGURE, folder / PARTS_TABLE]


def _finish(fig, ax, title: str, legend_height: float, path: Path) -> None:
    """A verdict map's legend, title and file."""
    import matplotlib.pyplot as plt

    ax.tick_params(length=0)
    verdict_legend(fig)
    ax.set_title(title, fontsize=9)
    fig.tight_layout(rect=(0, legend_height, 1, 1))
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def write_map(folder: Path) -> list[Path]:
    """fig_rules.csv (variant, claim, verdict; "not yet measured again" for a variant without
    rules.json, "–" for a claim its grid cannot judge) and fig_rules.png, into `folder`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    rows = load_verdicts(folder)
    with open(folder / TABLE, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["variant", "claim", "verdict"])
        for name, _, claims in rows:
            for k in CLAIMS:
                w.writerow(
                    [name, k, "not yet measured again" if claims is None else claims.get(k, "–")]
                )
    fig, ax = plt.subplots(figsize=(11, 1.6 + 0.45 * len(rows)))
    for i, (_, _, claims) in enumerate(rows):
        for j, k in enumerate(CLAIMS):
            verdict = (claims or {}).get(k)
            if verdict is not None:
                ax.add_patch(
                    plt.Rectangle((j, i), 1, 1, color=VERDICT_COLOURS[verdict], ec="white")
                )
        if claims is None:
            ax.text(4, i + 0.5, "not yet measured again", ha="center", va="center", fontsize=8)
    ax.set_xlim(0, len(CLAIMS))
    ax.set_ylim(len(rows), 0)  # the default row on top, as in the table
    ax.set_xticks([j + 0.5 for j in range(len(CLAIMS))], [f"claim {k}" for k in CLAIMS])
    ax.set_yticks([i + 0.5 for i in range(len(rows))], [label for _, label, _ in rows], fontsize=7)
    title = (
        "The paper's claims by RULES.md under each variant of the physics\n"
        "(10 trials x 250 x 30 a condition; claim 4 on part 4a)"
    )
    _finish(fig, ax, title, 0.07, folder / FIGURE)
    return [folder / FIGURE, folder / TABLE]


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    folder = Path(args[0]) if args else Path("docs/replication/robustness")
    if len(args) > 1 or not folder.is_dir():
        print(
            "usage: python -m fluidfish_lab.analysis.robustness_map [ROBUSTNESS_FOLDER] "
            f"(a folder of the variants' reports; {folder} is not a folder)",
            file=sys.stderr,
        )
        return 2
    for path in write_map(folder) + write_parts_map(folder):
        print(f"robustness map: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
