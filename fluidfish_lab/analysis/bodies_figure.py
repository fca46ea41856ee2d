"""The bodies experiment's figure (`fluidfish experiment bodies`): fig_bodies.png and its CSV,
drawn as Fig. 23 draws the topologies (replication_figures.experiment_figures calls it)."""

from __future__ import annotations

import json
from pathlib import Path

from .paper_figures import Curve, fig23_topology, median_trial, write_csv

__all__ = ["bodies_figure"]


def bodies_figure(out: Path, by: dict, figdir: Path) -> list[Path]:
    """The bodies experiment (kind `bodies`): in water, the built-in fish and each URDF body,
    every trial's distance and the median trials' x(t), as Fig. 23 draws the topologies;
    fig_bodies.csv holds every trial's distance."""
    from fluid_sim_node.config import WATER_DENSITY

    from ..grid import Condition, body_name, conditions

    meta = Path(out) / "experiment.json"
    plan = json.loads(meta.read_text()) if meta.is_file() else {}
    if plan.get("kind") != "bodies":
        return []
    conds = conditions(
        "bodies", plan.get("algorithm", "rcga"), plan.get("drag_model", "pressure"),
        bodies=plan["bodies"],
    )  # fmt: skip
    cells = [(c, c.name) for c in conds if c.name in by]
    if not cells:
        return []

    def label(c: Condition) -> str:
        return "built-in fish" if c.body is None else body_name(c.body)

    medians = [(label(c), median_trial(by[name])) for c, name in cells]
    path = fig23_topology(
        {label(c): [t.result["distance"] for t in by[name]] for c, name in cells},
        figdir / "fig_bodies.png",
        f"Water ({WATER_DENSITY:g} kg/m^3): final distance by body, every trial",
        [Curve(f"{lab}, median trial", med.t, med.x) for lab, med in medians],
        xlabel="body",
    )
    write_csv(
        figdir / "fig_bodies.csv",
        ["body", "joints", "trial", "distance_m"],
        [
            [label(c), c.joints, t.result["trial"], repr(float(t.result["distance"]))]
            for c, name in cells
            for t in by[name]
        ],
    )
    return [path]
