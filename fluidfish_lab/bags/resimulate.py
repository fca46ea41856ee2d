"""Re-running a recorded bag's episodes through the simulator, to check it reproduces them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evolution_node.recorder import episode_messages
from fluid_sim_node import SimConfig, open_world, streams
from fluidfish import timeline

from .reader import RunBag

__all__ = ["Resimulation", "resimulate"]


@dataclass(frozen=True)
class Resimulation:
    """How a re-simulation went: episodes re-run, and the largest deviation from the recording
    over joint angles, speeds, box positions and orientations (rad, rad/s, m, quaternion units)."""

    episodes: int
    max_deviation: float


def resimulate(bag) -> Resimulation:
    """Re-run every recorded episode of a decoded bag; the largest deviation from the recording.

    Compares joint angles and speeds, and every box's position and orientation, step by step.
    """
    run = bag.run
    sim, window, store = SimConfig(**run["sim"]), run["window_ns"], streams.typestore()
    prefix = "/population/" if run.get("record_all") else "/best/"
    best = {m.generation: m.best_genome.values for m in bag.stats()}
    pops = {
        timeline.episode_of(t, window): m for t, m in bag.messages.get("/population/genomes", [])
    }
    worst, count = 0.0, 0
    for gen, recorded in bag.episodes(prefix).items():
        genomes = (
            np.array([g.values for g in pops[gen].genomes])
            if prefix == "/population/"
            else np.array([best[gen]])
        )
        with open_world(sim.with_(batch_size=len(genomes))) as world:
            msgs, _, _ = episode_messages(
                world, genomes, run["steps"], gen, timeline.episode_start_ns(gen, window), prefix
            )
        again = RunBag(bag.path, bag.metadata, run)
        for topic, typename, t, data in msgs:
            again.messages.setdefault(topic, []).append((t, store.deserialize_cdr(data, typename)))
        rerun = again.episodes(prefix)[gen]
        for key in ("theta", "omega", "positions", "orientations"):
            a, b = getattr(rerun, key), getattr(recorded, key)
            if key in ("theta", "omega") and len(b) == len(a) - 1:
                a = a[:-1]  # a bag of before the final joint state was recorded (fluidfish 0.1)
            if a.shape != b.shape:
                raise ValueError(
                    f"generation {gen}: recorded {key} has shape {b.shape}, the re-run {a.shape}"
                )
            worst = max(worst, float(np.max(np.abs(a - b))))
        count += 1
    return Resimulation(episodes=count, max_deviation=worst)
