"""The controls of docs/replication/RULES.md section 6 that evolve (`fluidfish experiment
controls`, make replication-controls): random search of the RCGA's budget against the grid's
RCGA (claim 4b's numbers; its verdict is rules.json's), and the paper's literal setting (its
drag law, one engine step of 1/60 s, no centre-of-mass law) across the six densities: its
distances, claims 1, 6, 2 and 3 judged by the same rules, and each evolved fish's drift in
vacuum, the distance its own integrator gives it with no fluid at all (does evolution exploit
the artefact?). Into controls/controls.json, which REPLICATION.md renders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .controls import vacuum_distance
from .verdicts import judge_literal, load_grid, load_random

__all__ = ["control_runs", "write_control_runs"]


def _describe(x) -> dict:
    x = np.asarray(x, dtype=float)
    q1, med, q3 = np.percentile(x, [25, 50, 75])
    return {"n": int(x.size), "median": float(med), "q1": float(q1), "q3": float(q3)}


def _rcga(grid_out: Path, rho: float) -> list[float]:
    """The grid's RCGA final distances at density rho, 2 joints (result.json)."""
    from ..grid import cell

    return [
        json.loads(p.read_text())["distance"]
        for p in sorted(Path(grid_out, cell(rho, 2)).glob("trial-*/result.json"))
    ]


def control_runs(controls: Path, grid_out: Path) -> dict:
    """The numbers of the module docstring, from the controls experiment in `controls` and the
    grid in `grid_out` (what is finished of each)."""
    random = load_random(controls)
    out: dict = {
        "random": {
            f"{rho:g}": {"random": _describe(d), "rcga": _describe(_rcga(grid_out, rho))}
            for rho, d in sorted(random.items())
            if d and _rcga(grid_out, rho)
        }
    }
    literal = load_grid(controls, literal=True)
    rows = {}
    for (rho, joints), trials in sorted(literal.items()):
        folders = sorted(Path(controls).glob(f"rho{rho:g}-j{joints}-paper-literal/trial-*"))
        vacuum = [vacuum_distance(f) for f in folders if (f / "best_genome.json").is_file()]
        d = [t["distance"] for t in trials]
        rows[f"{rho:g}"] = {"distance": _describe(d), "vacuum": _describe(vacuum)}
    out["literal"] = rows
    out["literal_claims"] = judge_literal(literal)
    return out


def write_control_runs(controls: Path, grid_out: Path, dest: Path) -> Path:
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    path = dest / "controls.json"
    path.write_text(json.dumps(control_runs(controls, grid_out), indent=1) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    """`python -m fluidfish_lab.analysis.control_runs CONTROLS GRID DEST`."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 3:
        print(
            "usage: python -m fluidfish_lab.analysis.control_runs CONTROLS GRID DEST",
            file=sys.stderr,
        )
        return 2
    print(f"control_runs: {write_control_runs(*(Path(a) for a in args))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
