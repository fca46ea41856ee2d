"""One trial of an experiment, in-process or through the three nodes, to its result.json
(this module owns it): the final best fish's numbers behind claims 1-3."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from controller_node import Network, load_genome_file
from evolution_node import state
from evolution_node.config import RUN_SETTINGS, EvolutionConfig
from evolution_node.evaluator import run_episode
from evolution_node.inprocess import evolve
from evolution_node.results import ResultsWriter
from fluid_sim_node import open_world
from fluid_sim_node.config import PHYSICS_VERSION
from fluidfish.domain import claim_domain
from fluidfish.lifecycle import default_signals_and_die_with_parent

from ..analysis.figures import trajectory_measures
from ..bags.reader import read_bag
from ..grid import LEARNERS, ExperimentError, TrialSpec
from .plan import atomic_json, write_trial_timing
from .trialbag import write_trial_bag

#: The ROS domains a trial through the nodes claims one of: the first, and how many.
TRIAL_DOMAINS = (110, 100)

__all__ = ["run_trial", "episode_measures", "config_of"]


def run_trial(spec: TrialSpec, progress=None) -> dict:
    """Run trial `spec` to its end (or continue it); return its result (also in result.json).

    progress(spec, generation) is called after every finished generation.
    """
    folder = Path(spec.folder)
    done = folder / "result.json"
    if done.exists():
        return json.loads(done.read_text())
    if spec.condition.algorithm in LEARNERS:
        from .ppo import run_ppo_trial  # stable-baselines3 and torch only for its trials

        return run_ppo_trial(spec, progress)
    started = time.perf_counter()
    if spec.via_ros:
        folder.mkdir(parents=True, exist_ok=True)
        return _run_trial_via_ros(spec, progress, started)
    c = spec.condition
    config = config_of(spec)
    _drop_unresumable(spec, folder)
    resumed = (folder / "config.json").exists()
    results = ResultsWriter(
        folder,
        c.joints,
        {
            "trial": spec.index,
            "condition": c.name,
            "physics_version": PHYSICS_VERSION,
            **asdict(config),
        },
        resume=(folder / "config.json").exists(),
    )
    try:
        observers = [results] + (
            [lambda g: progress(spec, g.record.generation)] if progress is not None else []
        )
        outcome = evolve(config, observers, results.saved, spec.threads)
    finally:
        results.close()
    records = [r.to_dict() for r in outcome.generations]
    best = outcome.best_genome
    sim = config.sim_config(batch_size=1)
    result = _result(
        spec,
        sim,
        best,
        outcome.best_fitness,
        [r["best_fitness_so_far"] for r in records],
        [r["evaluations"] for r in records],
    )
    write_trial_bag(folder / "bag", sim, spec, records, best)
    write_trial_timing(folder, time.perf_counter() - started, resumed)
    atomic_json(done, result)
    return result


def _drop_unresumable(spec: TrialSpec, folder: Path) -> None:
    """A trial folder of before the one resume: its state cannot be replayed. Nothing of it is
    final (no result.json), and the same seed gives the same trial: it runs again, said in a
    note."""
    if (folder / state.FILE).exists() and not (folder / "config.json").exists():
        print(
            f"fluidfish experiment: note: {spec.condition.name} trial {spec.index} was saved by "
            "an older fluidfish (no state this one can continue); it runs again from generation "
            "0, to the same result",
            file=sys.stderr,
            flush=True,
        )
        shutil.rmtree(folder)


def _run_trial_via_ros(spec: TrialSpec, progress=None, started: float = 0.0) -> dict:
    """The trial through the three nodes (`fluidfish evolve`, in a ROS domain of its own),
    recorded as a bag holding every generation's statistics and the last generation's best
    episode. An interrupted trial continues (`fluidfish evolve --resume`: the one resume)."""
    folder, c = Path(spec.folder), spec.condition
    resume = (folder / "ros" / "config.json").is_file()
    if not resume:  # killed before its results folder was made: start afresh
        for leftover in ("ros", "bag"):
            if (folder / leftover).exists():
                shutil.rmtree(folder / leftover)
    try:
        domain, lock = claim_domain(*TRIAL_DOMAINS)
    except RuntimeError as exc:
        raise ExperimentError(str(exc)) from None
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    try:
        p = subprocess.run(
            _evolve_command(spec, folder, resume),
            env=env,
            capture_output=True,
            text=True,
            preexec_fn=default_signals_and_die_with_parent,
        )
    finally:
        lock.close()
    if p.returncode != 0:
        tail = (p.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise ExperimentError(
            f"trial {c.name} #{spec.index} through ROS failed (exit {p.returncode}): {tail}"
        )
    stats = read_bag(folder / "bag").stats()
    if progress is not None:
        for m in stats:
            progress(spec, m.generation)
    shutil.copy(folder / "ros" / "generations.csv", folder / "generations.csv")
    shutil.copy(folder / "ros" / "best_genome.json", folder / "best_genome.json")
    _, best = load_genome_file(folder / "best_genome.json")
    sim = config_of(spec).sim_config(batch_size=1)
    result = _result(
        spec,
        sim,
        best,
        float(stats[-1].best_fitness_so_far),
        [float(m.best_fitness_so_far) for m in stats],
        [int(m.evaluations) for m in stats],
    )
    result["via_ros"] = True
    write_trial_timing(folder, time.perf_counter() - started, resume)
    atomic_json(folder / "result.json", result)
    return result


def _evolve_command(spec: TrialSpec, folder: Path, resume: bool) -> list[str]:
    """The `fluidfish evolve` command line of a trial through the nodes: every setting of the
    run as its flag (as declared), its results and bag in the trial folder."""
    config = config_of(spec)
    values = {name: getattr(config, name) for name in RUN_SETTINGS}
    body = values.pop("robot_description")
    settings = [
        a
        for k, v in values.items()
        for a in ("--" + k.replace("_", "-"), v if isinstance(v, str) else repr(v))
    ]
    if body:  # its flag takes a file: the trial's body beside its results
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "body.urdf").write_text(body)
        settings += ["--body", str(folder / "body.urdf")]
    return [
        str(Path(sys.prefix) / "bin" / "fluidfish"),
        "evolve",
        *settings,
        "--out",
        str(folder / "ros"),
        "--bag",
        str(folder / "bag"),
        "--record-every",
        str(spec.generations),
    ] + (["--resume"] if resume else [])


def _result(
    spec: TrialSpec, sim, best, best_fitness: float, best_so_far: list, evaluations: list
) -> dict:
    """result.json of a finished trial: its plan, the final best fish's numbers, its curve."""
    c = spec.condition
    return {
        "condition": asdict(c),
        "name": c.name,
        "trial": spec.index,
        "seed": spec.seed,
        "generations": spec.generations,
        "population": spec.population,
        "best_fitness": best_fitness,
        # The actuator's limits the trial ran with (per joint, N m; rad/s): the limit sweeps'.
        "max_torque": [float(sim.torque_limit)] * sim.joints,
        "max_joint_speed": float(sim.max_joint_speed),
        **episode_measures(sim, best, spec.steps),
        "best_so_far": best_so_far,
        "evaluations": evaluations,
        "physics_version": PHYSICS_VERSION,
    }


def config_of(spec: TrialSpec):
    """The evolution settings of a trial (the same for both ways of running it)."""
    c = spec.condition
    return EvolutionConfig(
        algorithm=c.algorithm,
        population=spec.population,
        generations=spec.generations,
        seed=spec.seed,
        steps=spec.steps,
        **c.physics(),
    )


def episode_measures(sim, genome: np.ndarray, steps: int) -> dict:
    """The final best fish's numbers behind claims 1-3: distance, the wave's front-to-back lag,
    the tail/front amplitude ratio, unbend/bend speed per joint, its frequency."""
    with open_world(sim) as w:
        out = run_episode(
            w, Network(sim.joints, genome[None], sim.target_limit_deg), steps, record=True
        )
    return trajectory_measures(
        out.trajectory.theta[:, 0],
        out.trajectory.omega[:, 0],
        sim.time_step,
        float(out.distance[0]),
        float(out.fitness[0]),
    )
