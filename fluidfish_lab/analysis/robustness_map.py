"""The robustness study's verdicts by docs/replication/RULES.md in one picture: a row per
variant of the physics (grid.ROBUSTNESS's order), a column per claim, each cell coloured by the
claim's verdict in that variant's rules.json (`make robustness-rules-NAME`), a variant not yet
measured again left blank and said so. Written with its table as fig_rules.png and
fig_rules.csv into docs/replication/robustness/.

    python -m fluidfish_lab.analysis.robustness_map [ROBUSTNESS_FOLDER]   (make robustness-map)
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from ..grid import ROBUSTNESS
from .limits import VERDICT_COLOURS, verdict_legend

__all__ = ["load_verdicts", "write_map", "CLAIMS", "FIGURE", "TABLE"]

CLAIMS = tuple("12345678")
FIGURE, TABLE = "fig_rules.png", "fig_rules.csv"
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
    ax.tick_params(length=0)
    verdict_legend(fig)
    ax.set_title(
        "The paper's claims by RULES.md under each variant of the physics\n"
        "(10 trials x 250 x 30 a condition; claim 4 on part 4a)",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(folder / FIGURE, dpi=110, bbox_inches="tight")
    plt.close(fig)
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
    for path in write_map(folder):
        print(f"robustness map: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
