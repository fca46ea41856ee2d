"""The in-process evaluator: one generation = one batched episode of the physics core.

Fish k of the batch is driven by genome k's network. At each step t the network reads the
joint state at t (theta, omega) and sets the targets for the step to t + 1 (exactly what the
controller node does on each joint_states message); the fitness is paper eq. 11,
F = sum_{t=0}^{steps} x(t) with x(0) = 0, and the distance is x(steps).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
    """Evaluates batches of genomes in one reusable world of `batch_size` fish.

    On the MuJoCo world with the pressure law (`world.compiled`: with or without skin friction)
    an episode of networks runs as one compiled call without the GIL (`episode_kernel`), and
    `threads` > 1 splits the batch over that many worlds stepped on as many threads at once:
    a fish moves bit for bit as it does alone, so the fitnesses do not depend on the split.
    Elsewhere the episode steps in Python, on one thread (`threads` > 1 is refused there).
    """

    def __init__(self, sim: SimConfig, steps: int = 300, threads: int = 1) -> None:
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        self.sim = sim
        self.steps = steps
        self.layout = GenomeLayout(sim.joints)
        self.world = open_world(sim)
        self._parts: list = []
        self._pool = None
        threads = min(threads, sim.batch_size)
        if threads > 1:
            if not self.world.compiled:
                self.world.close()
                raise ValueError(
                    "threads > 1 needs the compiled MuJoCo world (engine mujoco, drag_model "
                    f"pressure, no skin friction), not engine {sim.engine} with drag_model "
                    f"{sim.drag_model}"
                )
            from concurrent.futures import ThreadPoolExecutor

            sizes = [len(a) for a in np.array_split(np.arange(sim.batch_size), threads)]
            self._parts = [open_world(replace(sim, batch_size=k)) for k in sizes]
            self._pool = ThreadPoolExecutor(threads, thread_name_prefix="episode")

    @property
    def threads(self) -> int:
        """Threads an episode of networks runs on."""
        return max(1, len(self._parts))

    def evaluate(self, genomes, record: bool = False) -> EpisodeOutcome:
        """Run one episode with genomes (N, size), N = the world's batch size."""
        genomes = self.layout.validate(genomes)
        if genomes.shape[0] != self.sim.batch_size:
            raise ValueError(
                f"got {genomes.shape[0]} genomes for a batch of {self.sim.batch_size} fish"
            )
        limit = self.sim.target_limit_deg
        if not record and self.world.compiled:
            from .episode_kernel import run_compiled  # numba: only where it runs
        if not record and self._parts:
            cuts = np.cumsum([0] + [w.N for w in self._parts])
            jobs = [
                self._pool.submit(
                    run_compiled, w, Network(self.sim.joints, genomes[a:b], limit), self.steps
                )
                for w, a, b in zip(self._parts, cuts[:-1], cuts[1:])
            ]
            fitness, distance, diverged = (
                np.concatenate(x) for x in zip(*[j.result() for j in jobs])
            )
            return EpisodeOutcome(fitness, distance, None, diverged)
        network = Network(self.sim.joints, genomes, limit)
        if not record and self.world.compiled:
            fitness, distance, diverged = run_compiled(self.world, network, self.steps)
            return EpisodeOutcome(fitness, distance, None, diverged)
        return run_episode(self.world, network, self.steps, record)

    def close(self) -> None:
        """Release the physics worlds (and the threads)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        for w in self._parts:
            w.close()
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
