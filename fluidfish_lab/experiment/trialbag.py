"""A trial's bag (this module owns it): every generation's statistics and best genome, and the
final best episode's streams, as one rosbag2 bag on the run's timeline."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import yaml
from rosbags.rosbag2 import StoragePlugin

from evolution_node.recorder import (
    TOPIC_TYPES,
    description_message,
    episode_messages,
    write_messages,
)
from fluid_sim_node import open_world, streams
from fluid_sim_node.config import PHYSICS_VERSION
from fluidfish import timeline

from ..grid import TrialSpec

__all__ = ["write_trial_bag"]


def write_trial_bag(
    path: Path, sim, spec: TrialSpec, records: list[dict], best: np.ndarray
) -> None:
    """A one-file rosbag2 bag: every generation's statistics and best-so-far genome, and the final
    best episode's streams (in the last generation's window), written aside and moved in."""
    window = timeline.window_ns(spec.steps, sim.time_step)
    msgs = [description_message(sim, 0)] + _stats_messages(records, window, sim.joints)
    last = spec.generations - 1
    with open_world(sim) as world:
        ep, _, _ = episode_messages(
            world, best[None], spec.steps, last, timeline.episode_start_ns(last, window), "/best/"
        )
    msgs += ep
    _write_aside(path, msgs, _run_metadata(spec, sim, window))


def _stats_messages(records: list[dict], window: int, joints: int) -> list[tuple]:
    """Every generation's GenerationStats, stamped at the end of its window."""
    msgs = []
    for r in records:
        t_end = timeline.generation_end_ns(r["generation"], window)
        genome = streams.make(
            "msgs_spec/msg/Genome", joints=joints, values=np.asarray(r["best_genome"], float)
        )
        stats = streams.make(
            "msgs_spec/msg/GenerationStats",
            header=streams.header(t_end, "world"),
            generation=r["generation"],
            evaluations=r["evaluations"],
            best_fitness=r["best_fitness"],
            mean_fitness=r["mean_fitness"],
            worst_fitness=r["worst_fitness"],
            best_distance=r["best_distance"],
            best_fitness_so_far=r["best_fitness_so_far"],
            best_genome=genome,
        )
        msgs.append(
            (
                "/generation_stats",
                TOPIC_TYPES["/generation_stats"],
                t_end,
                streams.serialize(stats),
            )
        )
    return msgs


def _run_metadata(spec: TrialSpec, sim, window: int) -> dict:
    """The run a trial's bag records in its custom data (what `bag info` and re-simulation
    read)."""
    return {
        "seed": spec.seed,
        "sim": sim.to_dict(),
        "window_ns": window,
        "steps": spec.steps,
        "record_all": False,
        "physics_version": PHYSICS_VERSION,
        "experiment": {"condition": spec.condition.name, "trial": spec.index},
    }


def _write_aside(path: Path, msgs: list, run: dict) -> None:
    """The bag written aside (.bag-writing) with the run in its metadata, then moved in."""
    aside = path.with_name(".bag-writing")  # a killed trial leaves at most this, ignored
    if aside.exists():
        shutil.rmtree(aside)
    if path.exists():  # a trial killed after its bag but before result.json: write again
        shutil.rmtree(path)
    aside.mkdir()
    tmp = aside / path.name  # rosbags names the storage file after its folder
    write_messages(tmp, msgs, StoragePlugin.MCAP)
    meta_path = tmp / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["rosbag2_bagfile_information"]["custom_data"] = {
        "fluidfish.run": json.dumps(run, sort_keys=True)
    }
    meta["rosbag2_bagfile_information"]["ros_distro"] = "jazzy"
    meta_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    os.replace(tmp, path)
    aside.rmdir()
