"""The paper's experiment grid: conditions, trials and their seeds (pure; no disk, no runs).

A condition is (fluid density, joints, algorithm, drag model), named e.g. `rho998.2-j2`,
`rho998.2-j2-cmaes`, `rho998.2-j2-paper`. Trial k of every condition is seeded from the
experiment seed and k alone (common random numbers across conditions).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fluid_sim_node.config import PAPER_DENSITIES, SimConfig, WATER_DENSITY

__all__ = ["KINDS", "ExperimentError", "Condition", "conditions", "trial_seed", "TrialSpec"]

KINDS = ("density", "topology", "all")


class ExperimentError(RuntimeError):
    """An experiment folder or request that cannot be used; the message says why."""


@dataclass(frozen=True)
class Condition:
    """One cell of the grid."""

    fluid_density: float
    joints: int
    algorithm: str = "rcga"
    drag_model: str = "pressure"
    engine: str = "pybullet"  # the experiment's, the same in every cell (not in the name)
    total_torque: float | None = (
        None  # N m over all joints, split evenly; None: SimConfig's per joint
    )

    @property
    def name(self) -> str:
        extra = "" if self.algorithm == "rcga" else f"-{self.algorithm}"
        extra += "" if self.drag_model == "pressure" else f"-{self.drag_model}"
        extra += "" if self.total_torque is None else f"-tau{self.total_torque:g}"
        return f"rho{self.fluid_density:g}-j{self.joints}{extra}"

    @property
    def max_torque(self) -> float:
        """The torque limit of each joint, N m."""
        return (
            SimConfig.max_torque if self.total_torque is None else self.total_torque / self.joints
        )


def conditions(
    kind: str,
    algorithm: str = "rcga",
    drag_model: str = "pressure",
    baselines: bool = False,
    densities=None,
    engine: str = "pybullet",
    total_torque: float | None = None,
) -> list[Condition]:
    """The grid of `kind`: density (Table 3, 2 joints; or `densities`), topology (2, 3, 5 joints
    in water) or all (both, sharing 2 joints in water). baselines adds CMA-ES (or RCGA, if the
    grid runs CMA-ES) and the paper's literal drag law (eq. 2) in water with 2 joints.
    total_torque (N m): every fish's joints share it evenly (a sensitivity study of the torque
    per joint, which the paper does not state); None: every joint has SimConfig's limit."""
    if kind not in KINDS:
        raise ExperimentError(f"experiment must be one of {', '.join(KINDS)}, got {kind!r}")
    water = WATER_DENSITY
    out = []
    if kind in ("density", "all"):
        out += [
            Condition(float(rho), 2, algorithm, drag_model, engine, total_torque)
            for rho in (densities or PAPER_DENSITIES)
        ]
    if kind in ("topology", "all"):
        out += [
            Condition(water, n, algorithm, drag_model, engine, total_torque) for n in (2, 3, 5)
        ]
    if baselines:
        other = "cmaes" if algorithm == "rcga" else "rcga"
        out += [
            Condition(water, 2, other, drag_model, engine, total_torque),
            Condition(
                water,
                2,
                algorithm,
                "paper" if drag_model != "paper" else "pressure",
                engine,
                total_torque,
            ),
        ]
    seen, unique = set(), []
    for c in out:
        if c not in seen:
            seen.add(c)
            unique.append(c)
    return unique


def trial_seed(experiment_seed: int, index: int) -> int:
    """The seed of trial `index`: from the experiment seed and the index only."""
    return int(
        np.random.SeedSequence([int(experiment_seed), int(index)]).generate_state(1)[0]
        % (2**31 - 1)
    )


@dataclass(frozen=True)
class TrialSpec:
    """Everything a worker process needs to run (or continue) one trial."""

    folder: str
    condition: Condition
    index: int
    seed: int
    generations: int
    population: int
    steps: int = 300
    via_ros: bool = False
    #: Threads of the trial's evaluator (the compiled MuJoCo world only; results do not depend
    #: on it): `fluidfish experiment` chooses them with the processes (`pool.cores_per_trial`).
    threads: int = 1
