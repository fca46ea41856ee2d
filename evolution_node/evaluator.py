"""The in-process evaluator: one generation = one batched episode of the physics core.

Fish k of the batch is driven by genome k's network. At each step t the network reads the
joint state at t (theta, omega) and sets the targets for the step to t + 1 (exactly what the
controller node does on each joint_states message); the fitness is paper eq. 11,
F = sum_{t=0}^{steps} x(t) with x(0) = 0, and the distance is x(steps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller_node import GenomeLayout, Network
from fluid_sim_node import BatchWorld, SimConfig, SwimTask, open_world

__all__ = ["Evaluator", "EpisodeOutcome", "Trajectory"]


@dataclass
class Trajectory:
    """Per-step record of an episode, t = 0..steps (steps + 1 rows), for every fish."""

    t: np.ndarray  # (T,) s
    com: np.ndarray  # (T, N, 3) m
    com_velocity: np.ndarray  # (T, N, 3) m/s
    theta: np.ndarray  # (T, N, n) rad
    omega: np.ndarray  # (T, N, n) rad/s
    targets: np.ndarray  # (T, N, n) rad, the command computed from the state at t
    body_positions: np.ndarray  # (T, N, B, 3) m
    body_orientations: np.ndarray  # (T, N, B, 4)
    x: np.ndarray  # (T, N) m, forward displacement
    buoyancy: np.ndarray  # (T, N, B, 3) N, of the step that led to t (0 at t = 0)
    drag: np.ndarray  # (T, N, B, 3) N
    drag_torque: np.ndarray  # (T, N, B, 3) N m


@dataclass
class EpisodeOutcome:
    """Fitness (N,) and distance (N,) of one episode (NaN for a fish whose physics diverged,
    flagged in `diverged`), with its trajectory if recorded."""

    fitness: np.ndarray
    distance: np.ndarray
    trajectory: Trajectory | None = None
    diverged: np.ndarray | None = None


class Evaluator:
    """Evaluates batches of genomes in one reusable world of `batch_size` fish."""

    def __init__(self, sim: SimConfig, steps: int = 300) -> None:
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        self.sim = sim
        self.steps = steps
        self.layout = GenomeLayout(sim.joints)
        self.world = open_world(sim)

    def evaluate(self, genomes, record: bool = False) -> EpisodeOutcome:
        """Run one episode with genomes (N, size), N = the world's batch size."""
        genomes = self.layout.validate(genomes)
        if genomes.shape[0] != self.sim.batch_size:
            raise ValueError(
                f"got {genomes.shape[0]} genomes for a batch of {self.sim.batch_size} fish"
            )
        return run_episode(
            self.world,
            Network(self.sim.joints, genomes, self.sim.target_limit_deg),
            self.steps,
            record,
        )

    def close(self) -> None:
        """Release the physics world."""
        self.world.close()

    def __enter__(self) -> "Evaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def run_episode(world: BatchWorld, controller, steps: int, record: bool = False) -> EpisodeOutcome:
    """Reset `world` and run `steps` steps of the swim task with `controller.targets(theta, omega)`
    (a Network, or an open-loop Gait, which is reset to t = 0 with the world)."""
    task = SwimTask(world, steps)
    if hasattr(controller, "reset"):
        controller.reset()
    rows = [] if record else None
    while not task.done:
        theta, omega = world.joint_angles(), world.joint_velocities()
        targets = controller.targets(theta, omega)
        if record:
            rows.append(_snapshot(world, theta, omega, targets))
        task.step(targets)
    traj = None
    if record:
        theta, omega = world.joint_angles(), world.joint_velocities()
        rows.append(_snapshot(world, theta, omega, controller.targets(theta, omega)))
        traj = Trajectory(
            t=np.arange(steps + 1) * world.config.time_step,
            **{k: np.array([r[k] for r in rows]) for k in rows[0]},
        )
    return EpisodeOutcome(task.fitness, task.distance, traj, task.diverged)


def _snapshot(world: BatchWorld, theta, omega, targets) -> dict:
    buoyancy, drag, torque = world.fluid_forces()
    return {
        "com": world.com_position(),
        "com_velocity": world.com_velocity(),
        "theta": theta,
        "omega": omega,
        "targets": targets,
        "body_positions": world.body_positions(),
        "body_orientations": world.body_orientations(),
        "x": world.forward_displacement(),
        "buoyancy": buoyancy,
        "drag": drag,
        "drag_torque": torque,
    }
