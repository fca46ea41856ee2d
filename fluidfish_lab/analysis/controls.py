"""The controls of docs/replication/RULES.md section 6 that need no evolution: the open-loop
sine baseline over a grid that contains its optimum (analysis.gaits.WIDE_SWEEP), per condition
of the paper's grid, into controls/sine_grid.{csv,md}. Each best gait is said with whether it
lies on an edge of the grid that the fish could go beyond (a frequency or phase edge; the
amplitude's edge is the joints' own target limit, and 30 Hz the controller's Nyquist rate)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..grid import cell
from .gaits import WIDE_FREQUENCIES, WIDE_SWEEP, wide_sine_gaits

__all__ = ["CONDITIONS", "sine_grid", "write_sine_grid", "vacuum_distance"]

#: kg/m^3: "vacuum", the smallest fluid density the simulator takes. The body keeps its own
#: density and gravity is off, so no force acts on the fish from outside (drag and buoyancy
#: 1e-9 of the fluid's): a fish that moves there moves by its integrator alone.
VACUUM = 1e-6


def vacuum_distance(folder: Path) -> float:
    """The distance (m) a trial's best fish covers in vacuum under the trial's own integrator
    settings (its substeps, its centre-of-mass law): zero for an integrator without drift, the
    drift itself otherwise (the paper's literal setting: does evolution exploit it?)."""
    import json

    from controller_node import Network, load_genome_file
    from evolution_node.evaluator import run_episode
    from fluid_sim_node import SimConfig, open_world

    from ..grid import Condition

    r = json.loads((Path(folder) / "result.json").read_text())
    cond = Condition(**r["condition"])
    physics = cond.physics() | {
        "fluid_density": VACUUM,
        "body_density": cond.fluid_density,
        "gravity": 0.0,
    }
    sim = SimConfig(**physics, batch_size=1)
    _, genome = load_genome_file(Path(folder) / "best_genome.json")
    with open_world(sim) as w:
        out = run_episode(w, Network(sim.joints, genome[None], sim.target_limit_deg), cond.steps)
    return float(out.distance[0])


#: (density, joints) of the paper's grid.
CONDITIONS = [(rho, 2) for rho in (1.2, 200.0, 400.0, 600.0, 800.0, 998.2)] + [
    (998.2, 3),
    (998.2, 5),
]


def sine_grid(engine: str = "mujoco") -> list[dict]:
    """The best gait of WIDE_SWEEP per condition of CONDITIONS, under the default physics."""
    from fluid_sim_node import SimConfig

    rows = []
    for rho, joints in CONDITIONS:
        d = wide_sine_gaits(SimConfig(engine=engine, fluid_density=rho, joints=joints))
        k = int(np.argmax(d))
        f, phase, amp = WIDE_SWEEP[k]
        # An inner frequency edge is a real edge (slower gaits were possible); the top one is
        # the controller's Nyquist rate, which no gait of the controller can pass.
        edge = f == WIDE_FREQUENCIES[0]
        rows.append(
            {
                "condition": cell(rho, joints),
                "gait": f"sine:{f:g}:{phase:g}:{amp:g}",
                "distance_m": float(d[k]),
                "frequency_hz": f,
                "phase_deg": phase,
                "amplitude_deg": amp,
                "on_an_open_edge": bool(edge),
                "gaits": len(WIDE_SWEEP),
            }
        )
    return rows


def write_sine_grid(dest: Path, engine: str = "mujoco") -> list[Path]:
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    rows = sine_grid(engine)
    with open(dest / "sine_grid.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [
        f"# The sine baseline over {len(WIDE_SWEEP)} gaits (frequency 0.5-30 Hz, phase lag -135 "
        "to 180 deg, amplitude 10-30 deg), engine " + engine,
        "",
        "| condition | best gait (Hz:deg:deg) | distance, m | on an open edge |",
        "|---|---|---|---|",
    ] + [
        f"| {r['condition']} | {r['gait']} | {r['distance_m']:.3f} | "
        f"{'yes' if r['on_an_open_edge'] else 'no'} |"
        for r in rows
    ]
    (dest / "sine_grid.md").write_text("\n".join(lines) + "\n")
    return [dest / "sine_grid.csv", dest / "sine_grid.md"]


def main(argv: list[str] | None = None) -> int:
    """`python -m fluidfish_lab.analysis.controls DEST` (make replication-sine-grid)."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m fluidfish_lab.analysis.controls DEST", file=sys.stderr)
        return 2
    for path in write_sine_grid(Path(args[0])):
        print(f"controls: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
