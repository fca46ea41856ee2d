"""The paper's experiments as trials on disk: run, resume, and the numbers behind each claim.

Layout of an experiment folder OUT:

    OUT/experiment.json                 what was asked (kind, scale, seed, physics); --resume checks it
    OUT/<condition>/trial-<k>/state.json     GA state after the last finished generation (atomic)
    OUT/<condition>/trial-<k>/generations.csv, best_genome.json, bag/   written when the trial ends
    OUT/<condition>/trial-<k>/result.json    the trial's final numbers: it marks the trial done
    OUT/<condition>/gaits.json          the best hand-designed sine gait of the condition (sweep)

A condition is (fluid density, joints, algorithm, drag model), named e.g. `rho998.2-j2`,
`rho998.2-j2-cmaes`, `rho998.2-j2-paper`. Trial k of every condition is seeded from the
experiment seed and k alone (common random numbers across conditions). A finished trial is
never run again; an interrupted trial continues from state.json and ends exactly as an
uninterrupted one: the RCGA's state, its generator included, is plain JSON; a CMA-ES trial's
state is the fitnesses told so far, replayed into a new optimiser of the same seed (pycma's
state is not plain data, but it is a deterministic function of the seed and the fitnesses).

Trials run in-process (the evaluator the nodes' run is checked against), in parallel processes.
"""
from __future__ import annotations

import csv
import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from fluid_sim_node.config import PAPER_DENSITIES, PHYSICS_VERSION, WATER_DENSITY

__all__ = ["Condition", "conditions", "trial_seed", "TrialSpec", "run_trial", "ExperimentError",
           "plan", "KINDS"]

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
    engine: str = "pybullet"        # the experiment's, the same in every cell (not in the name)
    total_torque: float | None = None   # N m over all joints, split evenly; None: SimConfig's per joint

    @property
    def name(self) -> str:
        extra = "" if self.algorithm == "rcga" else f"-{self.algorithm}"
        extra += "" if self.drag_model == "pressure" else f"-{self.drag_model}"
        extra += "" if self.total_torque is None else f"-tau{self.total_torque:g}"
        return f"rho{self.fluid_density:g}-j{self.joints}{extra}"

    @property
    def max_torque(self) -> float:
        """The torque limit of each joint, N m."""
        from fluid_sim_node import SimConfig

        return SimConfig.max_torque if self.total_torque is None else self.total_torque / self.joints


def conditions(kind: str, algorithm: str = "rcga", drag_model: str = "pressure",
               baselines: bool = False, densities=None, engine: str = "pybullet",
               total_torque: float | None = None) -> list[Condition]:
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
        out += [Condition(float(rho), 2, algorithm, drag_model, engine, total_torque)
                for rho in (densities or PAPER_DENSITIES)]
    if kind in ("topology", "all"):
        out += [Condition(water, n, algorithm, drag_model, engine, total_torque) for n in (2, 3, 5)]
    if baselines:
        other = "cmaes" if algorithm == "rcga" else "rcga"
        out += [Condition(water, 2, other, drag_model, engine, total_torque),
                Condition(water, 2, algorithm, "paper" if drag_model != "paper" else "pressure", engine, total_torque)]
    seen, unique = set(), []
    for c in out:
        if c not in seen:
            seen.add(c)
            unique.append(c)
    return unique


def trial_seed(experiment_seed: int, index: int) -> int:
    """The seed of trial `index`: from the experiment seed and the index only."""
    return int(np.random.SeedSequence([int(experiment_seed), int(index)]).generate_state(1)[0] % (2 ** 31 - 1))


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


def _atomic_json(path: Path, data) -> None:
    tmp = path.with_name("." + path.name + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(data, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def run_trial(spec: TrialSpec, progress=None) -> dict:
    """Run trial `spec` to its end (or continue it); return its result (also in result.json).

    progress(spec, generation) is called after every finished generation.
    """
    from controller_node.genome import save_genome_file

    from .inprocess import GenerationRecord, evolve
    from .results import COLUMNS
    from controller_node import GenomeLayout

    from .optim import RCGA, make_optimizer

    folder = Path(spec.folder)
    done = folder / "result.json"
    if done.exists():
        return json.loads(done.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    if spec.via_ros:
        return _run_trial_via_ros(spec, progress)
    c = spec.condition
    config = _config_of(spec)
    state_path = folder / "state.json"
    opt, saved, told = None, [], []
    if state_path.exists():
        state = json.loads(state_path.read_text())
        saved = [GenerationRecord(**dict(r, best_genome=tuple(r["best_genome"]))) for r in state["records"]]
        if c.algorithm == "rcga":
            opt = RCGA.from_state(state["optimizer"])
        else:                         # replay the told fitnesses (see the module docstring)
            told = [list(map(float, f)) for f in state["fitness"]]
            opt = make_optimizer(config.algorithm, GenomeLayout(config.joints), config.ga_config(), config.seed)
            for f in told:
                opt.ask()
                opt.tell(np.array(f))

    def after(rec, optimizer):
        records = [r.to_dict() for r in run_so_far + [rec]]
        if c.algorithm == "rcga":
            _atomic_json(state_path, {"optimizer": optimizer.state(), "records": records})
        else:
            told.append([float(x) for x in optimizer.fitness])
            _atomic_json(state_path, {"fitness": told, "records": records})
        run_so_far.append(rec)
        if progress is not None:
            progress(spec, rec.generation)

    run_so_far = list(saved)
    outcome = evolve(config, after, optimizer=opt, done=saved)
    records = [r.to_dict() for r in outcome.generations]
    best = outcome.best_genome
    sim = config.sim_config(batch_size=1)
    result = {"condition": asdict(c), "name": c.name, "trial": spec.index, "seed": spec.seed,
              "generations": spec.generations, "population": spec.population,
              "best_fitness": outcome.best_fitness, **episode_measures(sim, best, spec.steps),
              "best_so_far": [r["best_fitness_so_far"] for r in records],
              "evaluations": [r["evaluations"] for r in records], "physics_version": PHYSICS_VERSION}
    with open(folder / "generations.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for r in records:
            w.writerow([repr(r[k]) if isinstance(r[k], float) else r[k] for k in COLUMNS])
    save_genome_file(folder / "best_genome.json", c.joints, best, fitness=outcome.best_fitness,
                     generation=spec.generations - 1)
    write_trial_bag(folder / "bag", sim, spec, records, best)
    _atomic_json(done, result)
    return result


def _run_trial_via_ros(spec: TrialSpec, progress=None) -> dict:
    """The trial through the three nodes (`fluidfish evolve`, in a ROS domain of its own),
    recorded as a bag holding every generation's statistics and the last generation's best
    episode. An interrupted trial starts again from generation 0 (the rerun is identical)."""
    import subprocess
    import sys

    from .bags.reader import read_bag

    folder, c = Path(spec.folder), spec.condition
    for leftover in ("ros", "bag"):
        if (folder / leftover).exists():
            shutil.rmtree(folder / leftover)
    from fluidfish.domain import claim_domain
    from fluidfish.process import default_signals_and_die_with_parent

    try:
        domain, lock = claim_domain(110, 100)
    except RuntimeError as exc:
        raise ExperimentError(str(exc)) from None
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    cmd = [str(Path(sys.prefix) / "bin" / "fluidfish"), "evolve", "--generations", str(spec.generations),
           "--population", str(spec.population), "--seed", str(spec.seed),
           "--fluid-density", repr(float(c.fluid_density)), "--joints", str(c.joints), "--algorithm", c.algorithm,
           "--drag-model", c.drag_model, "--engine", c.engine, "--max-torque", repr(c.max_torque), "--steps", str(spec.steps), "--out", str(folder / "ros"),
           "--bag", str(folder / "bag"), "--record-every", str(spec.generations)]
    try:
        p = subprocess.run(cmd, env=env, capture_output=True, text=True,
                           preexec_fn=default_signals_and_die_with_parent)
    finally:
        lock.close()
    if p.returncode != 0:
        tail = (p.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise ExperimentError(f"trial {c.name} #{spec.index} through ROS failed (exit {p.returncode}): {tail}")
    stats = read_bag(folder / "bag").stats()
    if progress is not None:
        for m in stats:
            progress(spec, m.generation)
    shutil.copy(folder / "ros" / "generations.csv", folder / "generations.csv")
    shutil.copy(folder / "ros" / "best_genome.json", folder / "best_genome.json")
    from controller_node import load_genome_file

    _, best = load_genome_file(folder / "best_genome.json")
    sim = _config_of(spec).sim_config(batch_size=1)
    result = {"condition": asdict(c), "name": c.name, "trial": spec.index, "seed": spec.seed,
              "generations": spec.generations, "population": spec.population,
              "best_fitness": float(stats[-1].best_fitness_so_far), **episode_measures(sim, best, spec.steps),
              "best_so_far": [float(m.best_fitness_so_far) for m in stats],
              "evaluations": [int(m.evaluations) for m in stats], "physics_version": PHYSICS_VERSION,
              "via_ros": True}
    _atomic_json(folder / "result.json", result)
    return result


def _config_of(spec: TrialSpec):
    """The evolution settings of a trial (the same for both ways of running it)."""
    from .config import EvolutionConfig

    c = spec.condition
    return EvolutionConfig(algorithm=c.algorithm, population=spec.population, generations=spec.generations,
                           seed=spec.seed, steps=spec.steps, fluid_density=c.fluid_density, joints=c.joints,
                           drag_model=c.drag_model, engine=c.engine, max_torque=c.max_torque)


def episode_measures(sim, genome: np.ndarray, steps: int) -> dict:
    """The final best fish's numbers behind claims 1-3: distance, the wave's front-to-back lag,
    the tail/front amplitude ratio, unbend/bend speed per joint, its frequency."""
    from controller_node import Network
    from fluid_sim_node import open_world

    from .analysis.figures import bend_unbend_speeds, wave_lag
    from .evaluator import run_episode
    from .analysis.rhythm import joint_rhythm

    with open_world(sim) as w:
        out = run_episode(w, Network(sim.joints, genome[None], sim.target_limit_deg), steps, record=True)
    th, om = out.trajectory.theta[:, 0], out.trajectory.omega[:, 0]
    freq, amp = joint_rhythm(th, sim.time_step)
    bend, unbend = bend_unbend_speeds(th, om)
    return {"distance": float(out.distance[0]), "fitness": float(out.fitness[0]),
            "lag_s": wave_lag(th[:, 0], th[:, -1], sim.time_step),
            "amplitude_deg": amp.tolist(), "frequency_hz": freq.tolist(),
            "amplitude_ratio": float(amp[-1] / amp[0]) if amp[0] > 0 else math.nan,
            "bend_speed": bend.tolist(), "unbend_speed": unbend.tolist(),
            "unbend_over_bend": (unbend / bend).tolist()}


def write_trial_bag(path: Path, sim, spec: TrialSpec, records: list[dict], best: np.ndarray) -> None:
    """A one-file rosbag2 bag: every generation's statistics and best-so-far genome, and the final
    best episode's streams (in the last generation's window), written aside and moved in."""
    import yaml
    from rosbags.rosbag2 import StoragePlugin

    from fluid_sim_node import open_world, streams

    from .bags.writer import TOPIC_TYPES, episode_messages, ns_of, write_messages

    window = ns_of((spec.steps + 60) * sim.time_step)
    msgs = []
    for r in records:
        t_end = r["generation"] * window + window - 1_000_000
        genome = streams.make("msgs_spec/msg/Genome", joints=sim.joints, values=np.asarray(r["best_genome"], float))
        stats = streams.make("msgs_spec/msg/GenerationStats", header=streams.header(t_end, "world"),
                             generation=r["generation"], evaluations=r["evaluations"],
                             best_fitness=r["best_fitness"], mean_fitness=r["mean_fitness"],
                             worst_fitness=r["worst_fitness"], best_distance=r["best_distance"],
                             best_fitness_so_far=r["best_fitness_so_far"], best_genome=genome)
        msgs.append(("/generation_stats", TOPIC_TYPES["/generation_stats"], t_end, streams.serialize(stats)))
    last = spec.generations - 1
    with open_world(sim) as world:
        ep, _, _ = episode_messages(world, best[None], spec.steps, last, last * window, "/best/")
    msgs += ep
    aside = path.with_name(".bag-writing")     # a killed trial leaves at most this, ignored
    if aside.exists():
        shutil.rmtree(aside)
    if path.exists():          # a trial killed after its bag but before result.json: write again
        shutil.rmtree(path)
    aside.mkdir()
    tmp = aside / path.name    # rosbags names the storage file after its folder
    run = {"seed": spec.seed, "sim": sim.to_dict(), "window_ns": window, "steps": spec.steps,
           "record_all": False, "physics_version": PHYSICS_VERSION,
           "experiment": {"condition": spec.condition.name, "trial": spec.index}}
    write_messages(tmp, msgs, StoragePlugin.MCAP)
    meta_path = tmp / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["rosbag2_bagfile_information"]["custom_data"] = {"fluidfish.run": json.dumps(run, sort_keys=True)}
    meta["rosbag2_bagfile_information"]["ros_distro"] = "jazzy"
    meta_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    os.replace(tmp, path)
    aside.rmdir()


def plan(out: Path, kind: str, trials: int, generations: int, population: int, seed: int,
         algorithm: str, drag_model: str, baselines: bool, resume: bool, densities=None,
         via_ros: bool = False, engine: str = "pybullet", total_torque: float | None = None) -> list[TrialSpec]:
    """Check or create OUT/experiment.json; the trials still to run (finished ones left out)."""
    request = {"kind": kind, "trials": trials, "generations": generations, "population": population,
               "seed": seed, "algorithm": algorithm, "drag_model": drag_model, "baselines": baselines,
               "densities": list(densities) if densities else None, "physics_version": PHYSICS_VERSION,
               "engine": engine, "total_torque": total_torque}
    meta = out / "experiment.json"
    if meta.exists():
        if not resume:
            raise ExperimentError(f"{out} already holds an experiment; add --resume to continue it, "
                                  "or choose another --out (results are never overwritten)")
        saved = json.loads(meta.read_text())
        fixed = ("kind", "generations", "population", "seed", "algorithm", "drag_model", "baselines",
                 "densities", "physics_version", "engine", "total_torque")
        saved.setdefault("engine", "pybullet")       # experiments from before the engine choice
        saved.setdefault("total_torque", None)       # ... and before the torque budget
        differ = [f"{k} {saved.get(k)!r} -> {request[k]!r}" for k in fixed if saved.get(k) != request[k]]
        if differ:
            raise ExperimentError(f"--resume of {out} with other settings ({'; '.join(differ)}); only "
                                  "--trials may grow")
        if trials < saved["trials"]:
            request["trials"] = saved["trials"]
    elif out.exists() and any(out.iterdir()):
        raise ExperimentError(f"{out} exists and is not an experiment folder; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    _atomic_json(meta, request)
    specs = []     # trial-major: a partial run has the same trials done in every condition
    conds = conditions(kind, algorithm, drag_model, baselines, densities, engine, total_torque)
    for k in range(request["trials"]):
        for c in conds:
            folder = out / c.name / f"trial-{k:02d}"
            if (folder / "result.json").exists():
                continue
            specs.append(TrialSpec(str(folder), c, k, trial_seed(seed, k), generations, population,
                                   via_ros=via_ros))
    return specs


def run_experiment(specs: list[TrialSpec], jobs: int, total_trials: int, out=None) -> list[dict]:
    """Run `specs` on `jobs` processes with progress bars (trials done/total, generations/s, time
    left); return their results. Ctrl-C or SIGTERM (raised here as KeyboardInterrupt or the
    caller's exception) kills every worker at once: each finished generation is already on disk
    (state.json is replaced atomically), so nothing is lost. Workers die with this process even
    when it is SIGKILLed (PR_SET_PDEATHSIG), and ignore Ctrl-C and SIGTERM themselves: this
    process decides. A worker that dies otherwise ends the run with an ExperimentError."""
    import multiprocessing as mp
    import queue as queue_mod
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    from tqdm import tqdm

    ctx = mp.get_context("spawn")     # each worker builds its own engine; nothing inherited
    gens_left = 0
    for s in specs:
        state = Path(s.folder) / "state.json"
        done_gens = len(json.loads(state.read_text())["records"]) if state.exists() and s.condition.algorithm == "rcga" else 0
        gens_left += s.generations - done_gens
    results = []
    q = ctx.Queue()                   # generations finished, from the workers (given at spawn)
    pool = ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=ctx, initializer=_init_worker, initargs=(q,))
    # Ctrl-C and SIGTERM are only recorded while the pool runs, and acted on between two waits:
    # raised where they land, inside concurrent.futures (whose `with` blocks are not signal
    # safe), they could leave a future's lock held by this thread, and the pool's manager
    # thread, which the interpreter joins at exit, would wait on it for ever.
    received: list[int] = []
    held = _hold_signals(received)
    try:
        with tqdm(total=total_trials, initial=total_trials - len(specs), desc="trials", unit="trial",
                  file=out, position=0) as tbar, \
                tqdm(total=gens_left, desc="generations", unit="gen", file=out, position=1) as gbar:
            pending = {pool.submit(_worker, s) for s in specs}
            while pending:
                if received:
                    raise _Signalled(received[0])
                done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                n = 0
                while True:
                    try:
                        n += q.get_nowait()
                    except queue_mod.Empty:
                        break
                if n:
                    gbar.update(n)
                for f in done:
                    try:
                        results.append(f.result())
                    except BrokenProcessPool:
                        # A worker died. A signal to the whole process group (Ctrl-C in a
                        # terminal, `kill -TERM -<pgid>`, a service manager) may have reached
                        # it first: give ours a moment to land and stop as interrupted.
                        time.sleep(0.5)
                        if received:
                            raise _Signalled(received[0]) from None
                        raise ExperimentError(
                            "a trial process died (killed from outside, or out of memory); every "
                            "finished generation is saved: rerun with --resume") from None
                    tbar.update(1)
    except BaseException as exc:
        _stop_pool(pool)
        previous = _release_signals(held)
        if isinstance(exc, _Signalled):   # now delivered as the caller's handler would have
            handler = previous.get(exc.signum)
            if callable(handler):
                handler(exc.signum, None)     # raises: KeyboardInterrupt, the CLI's Terminated
            os.kill(os.getpid(), exc.signum)  # SIG_DFL: the default action, now
            raise KeyboardInterrupt() from None
        raise
    pool.shutdown()
    _release_signals(held)            # (a signal during the last wait: the run is complete anyway)
    return results


def _stop_pool(pool, grace: float = 10.0) -> None:
    """Kill the pool's workers (mid-generation work is redone from state.json on --resume), reap
    them, and shut the pool down waiting for its manager thread, but never longer than `grace`:
    `shutdown(wait=False)` left that thread for the interpreter's exit to join, and that join
    can hang for ever (CPython issue 83386). `fluidfish experiment` then exits with os._exit."""
    import threading

    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        proc.kill()
    deadline = time.monotonic() + grace
    for proc in procs:
        proc.join(max(0.0, deadline - time.monotonic()))
    closer = threading.Thread(target=pool.shutdown, kwargs={"wait": True, "cancel_futures": True},
                              name="pool-shutdown", daemon=True)
    closer.start()
    closer.join(max(0.0, deadline - time.monotonic()))


class _Signalled(Exception):
    """A Ctrl-C or SIGTERM recorded while the pool ran (see run_experiment)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _hold_signals(received: list[int]) -> dict:
    """Record Ctrl-C and SIGTERM in `received` instead of raising; the previous handlers (an
    empty dict off the main thread, where Python allows no handlers and nothing changes)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, lambda signum, frame: received.append(signum))
            for sig in (signal.SIGINT, signal.SIGTERM) if signal.getsignal(sig) is not signal.SIG_IGN}


def _release_signals(held: dict) -> dict:
    """Put the handlers `_hold_signals` replaced back; returns them."""
    import signal

    for sig, handler in held.items():
        signal.signal(sig, handler)
    return held


_progress_queue = None


def _init_worker(q) -> None:
    """Pool-worker start: keep the progress queue, die with the parent, leave Ctrl-C and SIGTERM
    to it (a signal to the whole group reaches the workers too; the parent stops them)."""
    import signal

    from fluidfish.process import die_with_parent

    global _progress_queue
    _progress_queue = q
    die_with_parent(signal.SIGKILL)        # SIGTERM is ignored here; state.json is atomic
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _worker(spec: TrialSpec) -> dict:
    """Process-pool entry: run one trial, reporting each finished generation on the queue."""
    return run_trial(spec, progress=lambda _spec, _gen: _progress_queue.put(1))


def gait_baseline(out: Path, condition: Condition, steps: int = 300) -> dict:
    """The best sine gait of the sweep (analysis.gaits.SWEEP) for `condition`, saved as gaits.json once."""
    from fluid_sim_node import SimConfig

    from .analysis.gaits import SWEEP, best_sine_gaits

    path = Path(out) / condition.name / "gaits.json"
    if path.exists():
        return json.loads(path.read_text())
    sim = SimConfig(fluid_density=condition.fluid_density, joints=condition.joints,
                    drag_model=condition.drag_model, engine=condition.engine, max_torque=condition.max_torque)
    d = best_sine_gaits(sim, steps)
    k = int(np.argmax(d))
    f, p = SWEEP[k]
    result = {"gait": f"sine:{f:g}:{p:g}", "distance": float(d[k]),
              "sweep": [{"gait": f"sine:{a:g}:{b:g}", "distance": float(x)} for (a, b), x in zip(SWEEP, d)]}
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_json(path, result)
    return result
