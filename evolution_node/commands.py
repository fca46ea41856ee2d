"""Subcommands of `fluidfish` beyond `episode`: evolve (the three nodes), analyze, replay, bench."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from fluidfish.process import die_with_parent

__all__ = ["register", "NodeProcesses", "node_command"]

NODES = (("fluid_sim_node", "fluid_sim_node"), ("controller_node", "controller_node"),
         ("evolution_node", "evolution_node"))


def node_command(executable: str) -> list[str]:
    """The command starting a node: the console script next to this interpreter."""
    return [str(Path(sys.prefix) / "bin" / executable)]


class Terminated(Exception):
    """SIGTERM arrived (raised from the handler `fluidfish` installs)."""


def _raise_terminated(signum, frame):
    raise Terminated()


def _effective_run(params_file: str | None, given: dict):
    """The evolution node's settings as it will see them: its defaults, then the params file's
    values for it (`/**`, `evolution` or `/evolution`), then the flags given."""
    import yaml

    from evolution_node.config import EvolutionConfig

    values: dict = {}
    if params_file:
        try:
            data = yaml.safe_load(Path(params_file).read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            from evolution_node.cli import UserError
            raise UserError(f"--params-file {params_file}: {exc}".splitlines()[0]) from None
        for key in ("/**", "evolution", "/evolution"):
            section = data.get(key) if isinstance(data, dict) else None
            if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
                values.update(section["ros__parameters"])
    values.update(given)
    known = set(EvolutionConfig.__dataclass_fields__)
    try:
        return EvolutionConfig(**{k: v for k, v in values.items() if k in known})
    except (ValueError, TypeError) as exc:
        from evolution_node.cli import UserError
        raise UserError(str(exc)) from None


def _finished_generations(out: Path) -> int:
    try:
        return max(0, len((out / "generations.csv").read_text().splitlines()) - 1)
    except OSError:
        return 0


class NodeProcesses:
    """Processes started together and stopped together (SIGINT, then SIGTERM, then SIGKILL)."""

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, argv: list[str], env: dict | None = None, **kw) -> subprocess.Popen:
        """Start a child in a session of its own that also dies with this process (SIGKILL too)."""
        proc = subprocess.Popen(argv, env=env, start_new_session=True, preexec_fn=die_with_parent, **kw)
        self.procs.append((name, proc))
        return proc

    def stop(self, grace: float = 5.0) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [p for _, p in self.procs if p.poll() is None]
            if not alive:
                return
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + grace
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)

    def __enter__(self) -> "NodeProcesses":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _discovery_env() -> dict:
    """The environment the nodes are started in: the user's, with discovery kept on this
    machine unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise."""
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


def cmd_evolve(args) -> int:
    """Start N fluid_sim/ann_controller pairs and the evolution node; wait for the run."""
    from evolution_node.cli import UserError

    if args.params_file is not None and not Path(args.params_file).is_file():
        raise UserError(f"--params-file {args.params_file} does not exist")
    out = Path(args.out) if args.out else Path("runs") / datetime.now(timezone.utc).strftime("evolve-%Y%m%dT%H%M%SZ")
    if args.resume:
        if args.out is None or not (out / "config.json").is_file():
            raise UserError(f"--resume needs --out, the results folder of the run to continue "
                            f"({out / 'config.json'} not found)")
    elif out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(f"--out {out} already exists and is not empty; choose another folder "
                        "(earlier results are never overwritten), or continue it with --resume")
    flags = {"generations": args.generations, "population": args.population, "seed": args.seed,
             "fluid_density": None if args.fluid_density is None else float(args.fluid_density),
             "joints": args.joints, "algorithm": args.algorithm, "drag_model": args.drag_model,
             "steps": args.steps, "substeps": args.substeps,
             "max_torque": None if args.max_torque is None else float(args.max_torque)}
    bag = None
    if args.bag is not None:
        bag = Path(args.bag)
        if bag.exists() and not args.resume:
            raise UserError(f"--bag {bag} already exists; choose another path (bags are never overwritten)")
        flags.update(bag=str(bag.resolve()), bag_storage=args.bag_storage, record_every=args.record_every)
    spaces = [f"/w{k}" for k in range(args.workers)] if args.workers > 1 else [""]
    if args.workers > 1:
        flags["workers"] = ",".join(spaces)
    if args.resume:
        flags["resume"] = "true"
    given = {k: v for k, v in flags.items() if v is not None}
    evo = [a for k, v in given.items() for a in ("-p", f"{k}:={v}")] + ["-p", f"out_dir:={out.resolve()}"]
    run = _effective_run(args.params_file, {k: v for k, v in given.items() if k != "resume"})
    if args.workers > run.population:
        raise UserError(f"--workers {args.workers} for a population of {run.population}: at most one worker a genome")
    common = ["--params-file", str(Path(args.params_file).resolve())] if args.params_file else []
    env = _discovery_env()
    print(f"fluidfish evolve: {run.algorithm}, {run.generations} generations x {run.population}, "
          f"seed {run.seed}, rho = {run.fluid_density} kg/m^3, {run.joints} joints, {args.workers} worker(s); "
          f"results in {out}" + (f" (resumed after generation {_finished_generations(out)})" if args.resume else ""),
          flush=True)
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        with NodeProcesses() as procs:
            pairs = _start_pairs(procs, spaces, common, env)
            evo_p = procs.start("evolution", node_command("evolution_node") + ["--ros-args"] + common + evo, env)
            lost: set = set()
            while True:
                rc = evo_p.poll()
                if rc is not None:
                    break
                for name, p in pairs:
                    if p.poll() is not None and name not in lost:
                        lost.add(name)
                        if len(spaces) == 1:
                            procs.stop()
                            print(f"fluidfish evolve: error: {name} exited with code {p.returncode}; run stopped",
                                  file=sys.stderr)
                            return 1
                        # With several workers the evolution node hands the pair's share to the others.
                        print(f"fluidfish evolve: warning: {name} exited with code {p.returncode}; its worker's "
                              "genomes go to the others", file=sys.stderr, flush=True)
                time.sleep(0.1)
    except (KeyboardInterrupt, Terminated) as exc:
        code = 130 if isinstance(exc, KeyboardInterrupt) else 143
        print(f"fluidfish evolve: interrupted after generation {_finished_generations(out)} of "
              f"{run.generations}; every node stopped; the finished generations are in {out} "
              f"(continue with --resume --out {out})", file=sys.stderr)
        return code
    finally:
        signal.signal(signal.SIGTERM, previous)
    if rc in (130, 143, -2, -15):
        print(f"fluidfish evolve: the evolution node was interrupted after generation "
              f"{_finished_generations(out)} of {run.generations}; results in {out}", file=sys.stderr)
        return 130 if rc in (130, -2) else 143
    if rc != 0:
        print(f"fluidfish evolve: error: the evolution node failed (exit code {rc}); see its log above",
              file=sys.stderr)
        return 1
    print(f"fluidfish evolve: done. Results: {out}/generations.csv (one row per generation), "
          f"{out}/best_genome.json" + (f", bag {bag}" if bag else "") + ". Watch the best swim: "
          f"fluidfish episode --genome {out}/best_genome.json --out best.csv", flush=True)
    return 0


def _start_pairs(procs, spaces: list[str], common: list[str], env: dict) -> list:
    """A fluid_sim and an ann_controller in each namespace ('' = the root); [(name, process)]."""
    pairs = []
    for ns in spaces:
        remap = ["-r", f"__ns:={ns}"] if ns else []
        for exe, node in (("fluid_sim_node", "fluid_sim"), ("controller_node", "ann_controller")):
            name = f"{ns}/{node}" if ns else node
            pairs.append((name, procs.start(name, node_command(exe) + ["--ros-args"] + remap + common, env)))
    return pairs


def cmd_worker(args) -> int:
    """One fluid_sim/ann_controller pair in a namespace, for an evolution node elsewhere."""
    from evolution_node.cli import UserError

    ns = "/" + args.namespace.strip("/")
    if ns == "/" or not all(part.replace("_", "a").isalnum() and not part[0].isdigit()
                            for part in ns.strip("/").split("/")):
        raise UserError(f"--namespace {args.namespace!r} is not a ROS namespace (letters, digits and _, "
                        "each part starting with a letter or _, e.g. w3)")
    if args.params_file is not None and not Path(args.params_file).is_file():
        raise UserError(f"--params-file {args.params_file} does not exist")
    common = ["--params-file", str(Path(args.params_file).resolve())] if args.params_file else []
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    domain = env.get("ROS_DOMAIN_ID", "0")
    reach = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET (the Jazzy default)")
    print(f"fluidfish worker: {ns}/fluid_sim and {ns}/ann_controller in ROS_DOMAIN_ID {domain}, discovery "
          f"{reach}; add {ns} to the evolution node's workers. Ctrl-C stops them.", flush=True)
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        with NodeProcesses() as procs:
            pairs = _start_pairs(procs, [ns], common, env)
            while True:
                for name, p in pairs:
                    if p.poll() is not None:
                        print(f"fluidfish worker: error: {name} exited with code {p.returncode}; worker stopped",
                              file=sys.stderr)
                        return 1
                time.sleep(0.1)
    except (KeyboardInterrupt, Terminated) as exc:
        print(f"fluidfish worker: {ns} stopped", file=sys.stderr)
        return 130 if isinstance(exc, KeyboardInterrupt) else 143
    finally:
        signal.signal(signal.SIGTERM, previous)


def cmd_soak(args) -> int:
    """`fluidfish soak`: see evolution_node/soak.py."""
    from evolution_node.soak import soak

    print(f"fluidfish soak: {args.episodes} episodes of {args.steps} steps x {args.population} fish "
          "through the three nodes", flush=True)
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        result = soak(args.episodes, args.steps, args.population,
                      progress=lambda ep: print(f"  episode {ep}/{args.episodes}", flush=True))
    except (KeyboardInterrupt, Terminated) as exc:
        print("fluidfish soak: interrupted; every node stopped", file=sys.stderr)
        return 130 if isinstance(exc, KeyboardInterrupt) else 143
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(result.report(args.max_growth_mb), flush=True)
    return 0 if result.ok(args.max_growth_mb) else 1


def cmd_experiment(args) -> int:
    """The paper's grid as trials on disk; statistics per claim into OUT/summary.md."""
    from evolution_node.cli import UserError
    from evolution_node.experiment import ExperimentError, conditions, gait_baseline, plan, run_experiment
    from evolution_node.replication import write_summary

    out = Path(args.out) if args.out else Path("runs") / datetime.now(timezone.utc).strftime(
        f"experiment-{args.kind}-%Y%m%dT%H%M%SZ")
    try:
        specs = plan(out, args.kind, args.trials, args.generations, args.population, args.seed,
                     args.algorithm, args.drag_model, args.baselines, args.resume, args.densities,
                     args.via_ros)
    except ExperimentError as exc:
        raise UserError(str(exc)) from None
    conds = conditions(args.kind, args.algorithm, args.drag_model, args.baselines, args.densities)
    total = sum(len(list((out / c.name).glob("trial-*/result.json"))) for c in conds) + len(specs)
    print(f"fluidfish experiment {args.kind}: {len(conds)} conditions x {args.trials} trials of {args.generations} "
          f"generations x {args.population}; {len(specs)} trial(s) to run on {args.jobs} process(es); "
          f"results in {out}", flush=True)
    for c in conds:
        g = gait_baseline(out, c)
        print(f"  {c.name}: best sine gait {g['gait']} swims {g['distance']:.3f} m", flush=True)
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        run_experiment(specs, args.jobs, total)
    except ExperimentError as exc:
        write_summary(out)
        raise UserError(str(exc)) from None
    except (KeyboardInterrupt, Terminated) as exc:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)   # a second signal must not cut the summary
        write_summary(out)
        print(f"fluidfish experiment: interrupted; every worker stopped, the finished generations are "
              f"saved. Continue with --resume --out {out}", file=sys.stderr)
        return 130 if isinstance(exc, KeyboardInterrupt) else 143
    finally:
        signal.signal(signal.SIGTERM, previous)
    write_summary(out)
    print(f"fluidfish experiment: done. {out}/summary.md (statistics per claim), trials under {out}/<condition>/",
          flush=True)
    return 0


def cmd_bench(args) -> int:
    from evolution_node import bench
    return bench.substeps_table() if args.substeps_table else bench.main(args.quick)


def _densities(text: str) -> list[float]:
    import argparse
    import math

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values or any(not math.isfinite(v) or v <= 0 for v in values) or len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"densities must be distinct positive numbers, got {text!r}")
    return values


def add_physics_flags(parser, positive_int, positive_float, with_defaults: bool = True) -> None:
    """--drag-model, --substeps, --max-torque: the physics choices of `episode` and `evolve`,
    with the simulator's defaults (or None, to leave them to a params file)."""
    from fluid_sim_node import DRAG_MODELS, SimConfig

    d = (lambda v: v) if with_defaults else (lambda v: None)
    parser.add_argument("--drag-model", choices=DRAG_MODELS, default=d(SimConfig.drag_model),
                        help=f"default {SimConfig.drag_model}; paper = eq. 2 literally (the control)")
    parser.add_argument("--substeps", type=positive_int, default=d(SimConfig.substeps),
                        help=f"engine steps per 1/60 s control step (default {SimConfig.substeps})")
    parser.add_argument("--max-torque", type=float, default=d(SimConfig.max_torque),
                        help=f"joint torque limit, N m (default {SimConfig.max_torque})")


def register(sub, positive_int, positive_float) -> None:
    """Add this module's subcommands to the `fluidfish` subparsers."""
    ev = sub.add_parser("evolve", help="run the three ROS 2 nodes together and evolve a fish")
    # Defaults None: a flag not given leaves the value to --params-file, else the node's default
    # (explicit flag > params file > default; tests/test_cli.py checks the order).
    ev.add_argument("--generations", type=positive_int, default=None, help="default 250 (paper)")
    ev.add_argument("--population", type=positive_int, default=None, help="default 30 (paper)")
    ev.add_argument("--seed", type=int, default=None, help="default 1")
    ev.add_argument("--fluid-density", type=positive_float, default=None, help="kg/m^3 (default water, 998.2)")
    ev.add_argument("--joints", type=positive_int, default=None, help="default 2")
    ev.add_argument("--algorithm", choices=["rcga", "cmaes"], default=None, help="default rcga")
    add_physics_flags(ev, positive_int, positive_float, with_defaults=False)
    ev.add_argument("--steps", type=positive_int, default=None, help="steps of 1/60 s per episode (default 300)")
    ev.add_argument("--out", default=None, help="results folder (default runs/evolve-<UTC time>)")
    ev.add_argument("--bag", default=None, help="record the run into this new rosbag2 bag")
    ev.add_argument("--bag-storage", choices=["mcap", "sqlite3"], default=None, help="default mcap")
    ev.add_argument("--record-every", type=positive_int, default=None,
                    help="record the best individual's episode every k-th generation (default 1)")
    ev.add_argument("--params-file", default=None, help="ROS 2 YAML parameters for the nodes (the rest); "
                    "with --workers > 1 the pairs are /w0/fluid_sim, ...: key them /**/fluid_sim or /**")
    ev.add_argument("--workers", type=positive_int, default=1,
                    help="sim/controller pairs (in /w0, /w1, ... when more than 1) sharing each generation")
    ev.add_argument("--resume", action="store_true",
                    help="continue the interrupted run in --out (and its --bag) with the same settings")
    ev.set_defaults(func=cmd_evolve)

    wk = sub.add_parser("worker", help="one sim/controller pair in a namespace, for an evolution node "
                        "on this or another host")
    wk.add_argument("--namespace", required=True, help="e.g. w3: the pair is /w3/fluid_sim, /w3/ann_controller")
    wk.add_argument("--params-file", default=None, help="ROS 2 YAML parameters for the two nodes")
    wk.set_defaults(func=cmd_worker)

    from evolution_node.experiment import KINDS
    xp = sub.add_parser("experiment", help="the paper's experiments: trials, statistics per claim")
    xp.add_argument("kind", choices=KINDS, help="density (Table 3, 2 joints), topology (2/3/5 joints in water), all")
    xp.add_argument("--trials", type=positive_int, default=30, help="trials per condition (paper 30)")
    xp.add_argument("--generations", type=positive_int, default=250, help="default 250 (paper)")
    xp.add_argument("--population", type=positive_int, default=30, help="default 30 (paper)")
    xp.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1,
                    help="parallel trial processes (default: all cores)")
    xp.add_argument("--algorithm", choices=["rcga", "cmaes"], default="rcga")
    from fluid_sim_node import DRAG_MODELS, SimConfig
    xp.add_argument("--drag-model", choices=DRAG_MODELS, default=SimConfig.drag_model)
    xp.add_argument("--baselines", action="store_true",
                    help="add CMA-ES and the paper's literal drag law (eq. 2) in water, 2 joints")
    xp.add_argument("--densities", type=_densities, default=None,
                    help="comma-separated fluid densities, kg/m^3, for the density grid (default Table 3's six)")
    xp.add_argument("--seed", type=int, default=1)
    xp.add_argument("--out", default=None, help="experiment folder (default runs/experiment-<kind>-<UTC time>)")
    xp.add_argument("--resume", action="store_true", help="continue the experiment in --out")
    xp.add_argument("--via-ros", action="store_true", help="run each trial through the three nodes (fluidfish evolve, a ROS domain of its own)")
    xp.set_defaults(func=cmd_experiment)

    so = sub.add_parser("soak", help="many episodes through the three nodes, memory watched, no process left")
    so.add_argument("--episodes", type=positive_int, default=300, help="episodes (one generation each; default 300)")
    so.add_argument("--steps", type=positive_int, default=300, help="steps per episode (default 300)")
    so.add_argument("--population", type=positive_int, default=4, help="fish per episode (default 4)")
    so.add_argument("--max-growth-mb", type=positive_float, default=10.0,
                    help="allowed resident-memory growth per process after the warm-up, MB per 100 episodes")
    so.set_defaults(func=cmd_soak)

    be = sub.add_parser("bench", help="benchmarks: ratios measured side by side in one run")
    be.add_argument("--quick", action="store_true", help="fewer repetitions")
    be.add_argument("--substeps-table", action="store_true",
                    help="the table the default substeps were chosen from (drift, accuracy, cost)")
    be.set_defaults(func=cmd_bench)
    register_bag_commands(sub, positive_float)


def _read(path, raw=False):
    from evolution_node.bagread import BagReadError, read_bag
    from evolution_node.cli import UserError

    try:
        bag = read_bag(path, raw=raw)
    except BagReadError as exc:
        raise UserError(str(exc)) from None
    for p in bag.problems:
        print(f"fluidfish: warning: {bag.path}: {p}", file=sys.stderr)
    return bag


def cmd_analyze(args) -> int:
    """Bags -> figures, tables, GIFs; or an experiment folder -> the replication figures."""
    from evolution_node.analysis import analyze
    from evolution_node.cli import UserError

    if len(args.bags) == 1 and (Path(args.bags[0]) / "experiment.json").is_file():
        from evolution_node.replication import write_summary
        from evolution_node.replication_figures import experiment_figures

        try:
            made = experiment_figures(Path(args.bags[0]), Path(args.out))
        except OSError as exc:
            raise UserError(f"cannot write into --out {args.out}: {exc.strerror}") from None
        write_summary(Path(args.bags[0]))
        print(f"fluidfish analyze: {len(made)} experiment figures (and their CSVs) in {args.out}; "
              f"statistics in {Path(args.bags[0]) / 'summary.md'}")
        return 0
    bags = [_read(p) for p in args.bags]
    empty = [str(b.path) for b in bags if not b.messages.get("/generation_stats")]
    if empty:
        raise UserError(f"no finished generation in {', '.join(empty)}")
    out = Path(args.out)
    try:
        analyze(bags, out, gif=not args.no_gif)
    except OSError as exc:
        raise UserError(f"cannot write into --out {out}: {exc.strerror}") from None
    print(f"fluidfish analyze: figures, tables (summary.md, *.csv){'' if args.no_gif else ' and GIFs'} in {out}")
    return 0


def resimulate(bag) -> dict:
    """Re-run every recorded episode of a decoded bag; the largest deviation from the recording.

    Compares joint angles and speeds, and every box's position and orientation, step by step.
    """
    import numpy as np

    from evolution_node.bagread import RunBag
    from evolution_node.recording import episode_messages
    from fluid_sim_node import FishWorld, SimConfig, streams

    run = bag.run
    sim, window, store = SimConfig(**run["sim"]), run["window_ns"], streams.typestore()
    prefix = "/population/" if run.get("record_all") else "/best/"
    best = {m.generation: m.best_genome.values for m in bag.stats()}
    pops = {t // window: m for t, m in bag.messages.get("/population/genomes", [])}
    worst, count = 0.0, 0
    for gen, recorded in bag.episodes(prefix).items():
        genomes = (np.array([g.values for g in pops[gen].genomes]) if prefix == "/population/"
                   else np.array([best[gen]]))
        with FishWorld(sim.with_(batch_size=len(genomes))) as world:
            msgs, _, _ = episode_messages(world, genomes, run["steps"], gen, gen * window, prefix)
        again = RunBag(bag.path, bag.metadata, run)
        for topic, typename, t, data in msgs:
            again.messages.setdefault(topic, []).append((t, store.deserialize_cdr(data, typename)))
        rerun = again.episodes(prefix)[gen]
        for key in ("theta", "omega", "positions", "orientations"):
            if rerun[key].shape != recorded[key].shape:
                raise ValueError(f"generation {gen}: recorded {key} has shape {recorded[key].shape}, "
                                 f"the re-run {rerun[key].shape}")
            worst = max(worst, float(np.max(np.abs(rerun[key] - recorded[key]))))
        count += 1
    return {"episodes": count, "max_deviation": worst}


def cmd_replay(args) -> int:
    """Publish a bag onto ROS topics, or re-simulate it."""
    import json

    from evolution_node.cli import UserError

    if args.rate <= 0:
        raise UserError(f"--rate must be > 0, got {args.rate}")
    if args.resimulate:
        bag = _read(args.bag)
        if not bag.run:
            raise UserError(f"{args.bag} holds no run metadata to re-simulate with")
        from fluid_sim_node import PHYSICS_VERSION
        recorded = bag.run.get("physics_version", 1)
        if recorded != PHYSICS_VERSION:
            raise UserError(f"{args.bag} was recorded under physics version {recorded} "
                            f"(drag model {bag.run.get('sim', {}).get('drag_model', '?')}); this is version "
                            f"{PHYSICS_VERSION}, so a re-simulation cannot reproduce it")
        result = resimulate(bag)
        print(json.dumps(result))
        if result["episodes"] == 0:
            raise UserError(f"{args.bag} holds no recorded episode to re-simulate")
        if result["max_deviation"] > 1e-9:
            recorded_with = bag.run.get("versions", {}).get("fluidfish")
            print(f"fluidfish replay: the re-simulation deviates from the recording by "
                  f"{result['max_deviation']:.3g} (recorded with fluidfish {recorded_with}: other physics "
                  "code or parameters?)", file=sys.stderr)
            return 1
        return 0
    bag = _read(args.bag, raw=True)
    if args.topics:
        unknown = sorted(set(args.topics) - set(bag.messages))
        if unknown:
            raise UserError(f"--topics: {', '.join(unknown)} not in the bag (it has {', '.join(sorted(bag.messages))})")
    from evolution_node.replay.node import replay
    n = replay(bag, rate=args.rate, loop=args.loop, topics=args.topics, wait_subscribers=args.wait_subscribers)
    print(f"fluidfish replay: published {n} messages")
    return 0


def register_bag_commands(sub, positive_float) -> None:
    an = sub.add_parser("analyze", help="bags -> the paper's figures, tables and a GIF (no ROS needed)")
    an.add_argument("bags", nargs="+", help="bag folders (one per condition), or one experiment folder")
    an.add_argument("--out", required=True, help="folder for the figures and tables")
    an.add_argument("--no-gif", action="store_true", help="skip the animations")
    an.set_defaults(func=cmd_analyze)

    rp = sub.add_parser("replay", help="publish a bag onto ROS topics (or --resimulate it)")
    rp.add_argument("bag")
    rp.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1: recorded timing)")
    rp.add_argument("--loop", action="store_true")
    rp.add_argument("--topics", nargs="+", default=None)
    rp.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                    help="wait up to S s for a subscriber on every topic before starting")
    rp.add_argument("--resimulate", action="store_true",
                    help="re-run the recorded genomes; print the largest deviation from the recording")
    rp.set_defaults(func=cmd_replay)
