"""`fluidfish experiment`: the paper's grid as trials on disk, statistics per claim."""

from __future__ import annotations

import os
import signal
import sys
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path

from fluidfish.lifecycle import ignore_signals, sigterm_raises

from .common import (
    Terminated,
    UserError,
    field_flag,
    file_text,
    me,
    positive_float,
    positive_int,
)

__all__ = ["register", "cmd_experiment"]


def cmd_experiment(args) -> int:
    """The paper's grid as trials on disk; statistics per claim into OUT/summary.md."""
    from fluidfish_lab.analysis.summary import write_summary
    from fluidfish_lab.experiment.midrun import complete_mid_runs

    if args.list_variants:
        from fluidfish_lab.grid import ROBUSTNESS

        print("\n".join(v.name for v in ROBUSTNESS if not v.made_by))
        return 0
    robustness_settings(args)
    out = (
        Path(args.out)
        if args.out
        else Path("runs")
        / datetime.now(timezone.utc).strftime(f"experiment-{args.kind}-%Y%m%dT%H%M%SZ")
    )
    fill_settings(args, out)
    client = _cluster_client(args)  # before the experiment folder: a refused cluster leaves none
    specs, conds = _planned(args, out, client)
    total = sum(len(list((out / c.name).glob("trial-*/result.json"))) for c in conds) + len(specs)
    jobs = None
    if client is not None:
        specs = [replace(s, threads=1) for s in specs]  # each Dask worker thread runs one trial
        where = f"the Dask cluster at {args.scheduler}"
    else:
        jobs, threads = cores_per_trial(args, conds, len(specs))
        specs = [replace(s, threads=threads) for s in specs]
        where = f"{jobs} process(es) x {threads} thread(s)"
    again = f"{me()} experiment --resume --out {out}" + (
        f" --scheduler {args.scheduler}" if client is not None else ""
    )
    _announce(args, out, conds, len(specs), where)
    failed = _run_trials(args, out, client, specs, jobs, total, again)
    if client is not None:
        client.close()
    complete_mid_runs(out)  # trials finished before trials recorded their mid-run elite
    write_summary(out)
    if failed:
        for line in failed:
            print(f"fluidfish experiment: {line}", file=sys.stderr)
        raise UserError(
            f"{len(failed)} trial(s) failed (above); the others are done. Run them again "
            f"with: {again}"
        )
    print(
        f"fluidfish experiment: done. {out}/summary.md (statistics per claim), trials under "
        f"{out}/<condition>/",
        flush=True,
    )
    return 0


def _announce(args, out: Path, conds, to_run: int, where: str) -> None:
    """The experiment's first lines: what runs where, and each condition's best sine gait
    (its open-loop baseline, gaits.json)."""
    from fluidfish_lab.experiment import gait_baseline

    print(
        f"fluidfish experiment {args.kind}: {len(conds)} conditions x {args.trials} trials of "
        f"{args.generations} "
        f"generations x {args.population}; {to_run} trial(s) to run on {where}; "
        f"results in {out}",
        flush=True,
    )
    for c in conds:
        try:
            g = gait_baseline(out, c)
        except OSError as exc:
            raise UserError(f"cannot write into {out}: {exc.strerror or exc}") from None
        print(f"  {c.name}: best sine gait {g['gait']} swims {g['distance']:.3f} m", flush=True)


def _planned(args, out: Path, client) -> tuple[list, list]:
    """The trials still to run and the experiment's conditions (UserError for a bad request,
    the cluster's client closed then)."""
    from fluidfish_lab.experiment import ExperimentError, conditions, plan
    from fluidfish_lab.grid import VARIANT_NAMES

    variants = {name: getattr(args, name) for name in VARIANT_NAMES}
    try:
        specs = plan(
            out,
            args.kind,
            args.trials,
            args.generations,
            args.population,
            args.seed,
            args.algorithm,
            args.drag_model,
            args.baselines,
            args.resume,
            args.densities,
            args.via_ros,
            args.engine,
            args.ppo,
            args.bodies,
            **variants,
        )
        conds = conditions(
            args.kind,
            args.algorithm,
            args.drag_model,
            args.baselines,
            args.densities,
            args.engine,
            args.ppo,
            args.bodies,
            **variants,
        )
    except ExperimentError as exc:
        if client is not None:
            client.close()
        raise UserError(str(exc)) from None
    return specs, conds


def _run_trials(args, out: Path, client, specs, jobs, total: int, again: str) -> list[str]:
    """Run the trials on local processes or the cluster; the failed trials' lines. A signal
    or a lost scheduler ends the command in one line with the finished trials saved."""
    from fluidfish_lab.analysis.summary import write_summary
    from fluidfish_lab.experiment import ExperimentError, run_experiment

    with sigterm_raises():
        failed: list[str] = []
        try:
            if client is None:
                run_experiment(specs, jobs, total)
            else:
                from fluidfish_lab.experiment.cluster import SchedulerLost, run_on_cluster

                try:
                    _, failed = run_on_cluster(client, specs, out, total, args.shared_out)
                except SchedulerLost:
                    write_summary(out)
                    raise UserError(
                        f"the Dask scheduler at {args.scheduler} went away; the finished trials "
                        f"are saved in {out}. Continue with: {again}"
                    ) from None
        except ExperimentError as exc:
            write_summary(out)
            raise UserError(str(exc)) from None
        except OSError as exc:  # a trial could not write its folder (read-only, full, removed)
            raise UserError(
                f"a trial cannot write into {out}: {exc.strerror or exc}; the finished "
                f"generations are saved. Continue with: {again}"
            ) from None
        except (KeyboardInterrupt, Terminated) as exc:
            ignore_signals(signal.SIGTERM)  # a second signal must not cut the summary
            write_summary(out)
            print(
                "fluidfish experiment: interrupted; every worker stopped, the finished "
                f"generations are saved. Continue with: {again}",
                file=sys.stderr,
            )
            # Out now, past the interpreter's exit hooks: concurrent.futures' one joins the process
            # pool's manager thread, which can hang for ever once its workers were killed (CPython
            # issue 83386). Everything of the run is on disk (atomic writes) and flushed here.
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(130 if isinstance(exc, KeyboardInterrupt) else 143)
    return failed


def _cluster_client(args):
    """A client of `--scheduler`'s Dask cluster (None without the flag), its logging quiet: a
    lost scheduler is reported in one line, not Dask's reconnection messages."""
    if args.scheduler is None:
        if any((args.tls_ca_file, args.tls_cert, args.tls_key)):
            raise UserError(
                "--tls-ca-file, --tls-cert and --tls-key go with --scheduler tls://..."
            )
        return None
    import logging

    from fluidfish_lab.experiment import ExperimentError
    from fluidfish_lab.experiment.cluster import connect

    tls = None
    given = [args.tls_ca_file, args.tls_cert, args.tls_key]
    if any(given):
        if not all(given):
            raise UserError("a TLS client needs all three of --tls-ca-file, --tls-cert, --tls-key")
        tls = {"ca_file": args.tls_ca_file, "cert": args.tls_cert, "key": args.tls_key}
    for name in ("distributed", "tornado"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    try:
        return connect(args.scheduler, tls)
    except ExperimentError as exc:
        raise UserError(str(exc)) from None


def robustness_settings(args) -> None:
    """A kind, or a folder to resume, is needed. `experiment robustness --variant NAME`: the
    paper's grid (kind `all`) with the variant's settings (grid.ROBUSTNESS) and, where no flag
    gives it, the study's scale. A flag that contradicts the variant is refused in one line."""
    from fluidfish_lab.grid import ROBUSTNESS_SCALE, ExperimentError, robustness_variant

    if args.kind is None and args.out is None:
        raise UserError(
            "which experiment? give its kind (density, topology, all, optimisers, limits), or "
            "--resume --out DIR to continue one"
        )
    if args.kind != "robustness":
        if args.variant is not None:
            raise UserError(
                "--variant names a robustness variant: experiment robustness --variant NAME"
            )
        return
    if args.variant is None:
        raise UserError(
            "experiment robustness needs --variant NAME (their names: fluidfish experiment "
            "--list-variants)"
        )
    try:
        variant = robustness_variant(args.variant)
    except ExperimentError as exc:
        raise UserError(str(exc)) from None
    for key, value in variant.settings:
        given = getattr(args, key)
        if given is not None and given != value:
            raise UserError(
                f"--{key.replace('_', '-')} {given} contradicts robustness variant "
                f"{variant.name}, which sets {value}"
            )
        setattr(args, key, value)
    for key, value in ROBUSTNESS_SCALE.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    args.kind = "all"


def fill_settings(args, out: Path) -> None:
    """The experiment's settings that no flag gives: on `--resume`, the experiment's own
    (OUT/experiment.json), so that `--resume --out DIR`, as an interrupted experiment prints it,
    continues any experiment; else the defaults. A flag given is still checked against the
    experiment by `plan` (only --trials may grow)."""

    from evolution_node.config import EvolutionConfig
    from fluid_sim_node import SimConfig
    from fluidfish.params import param_specs

    declared = {s.name: s.default for s in param_specs(EvolutionConfig)}
    defaults = {
        "trials": 30,
        "generations": declared["generations"],
        "population": declared["population"],
        "seed": declared["seed"],
        "algorithm": declared["algorithm"],
        "drag_model": SimConfig.drag_model,
        "engine": "mujoco",
        "baselines": False,
        "densities": None,
        "ppo": False,
        "via_ros": False,
        "bodies": None,
    }
    from fluidfish_lab.grid import VARIANT_NAMES

    defaults |= {name: None for name in VARIANT_NAMES}
    saved: dict = {}
    if args.resume and (out / "experiment.json").is_file():
        from fluidfish_lab.experiment.plan import ExperimentError, read_experiment

        try:
            saved = read_experiment(out)
        except ExperimentError as exc:
            raise UserError(str(exc)) from None
    for name, default in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, saved.get(name, default))
    if args.kind is None:
        args.kind = saved.get("kind")
    if args.kind is None:
        raise UserError(
            "which experiment? give its kind (density, topology, all, optimisers, limits), or "
            "--resume --out DIR to continue one"
        )


def cores_per_trial(args, conds, trials: int) -> tuple[int, int]:
    """(processes, threads per trial): `--jobs` processes, never more than trials to run, and
    the cores left over as threads of each trial's evaluator where its world runs compiled (the
    MuJoCo world, pressure law; `--threads` overrides), so that processes x threads is the
    machine's cores: a 2-core machine runs 2 trials of 1 thread, or 1 trial of 2."""
    cores = os.cpu_count() or 1
    jobs = max(1, min(args.jobs, trials))
    from fluid_sim_node import SimConfig

    compiled = not args.via_ros and all(SimConfig(**c.physics()).compiled for c in conds)
    if args.threads is not None and args.threads > 1 and not compiled:
        raise UserError(
            "--threads > 1 needs trials on the compiled MuJoCo world (--engine mujoco, "
            "--drag-model pressure, in-process)"
        )
    threads = args.threads if args.threads is not None else max(1, cores // jobs)
    threads = threads if compiled else 1
    if jobs * threads > cores:
        print(
            f"fluidfish experiment: note: {jobs} processes x {threads} threads on {cores} "
            "cores: they will share them",
            file=sys.stderr,
            flush=True,
        )
    return jobs, threads


def densities_arg(text: str) -> list[float]:
    import argparse
    import math

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None
    if (
        not values
        or any(not math.isfinite(v) or v <= 0 for v in values)
        or len(set(values)) != len(values)
    ):
        raise argparse.ArgumentTypeError(
            f"densities must be distinct positive numbers, got {text!r}"
        )
    return values


def register(sub) -> None:
    """Add `experiment` to the `fluidfish` subparsers."""
    from fluidfish_lab.experiment import KINDS

    xp = sub.add_parser("experiment", help="the paper's experiments: trials, statistics per claim")
    xp.add_argument(
        "kind",
        nargs="?",
        choices=KINDS + ("robustness",),
        help="density (Table 3, 2 joints), topology (2/3/5 joints in water), all (both), "
        "optimisers (RCGA, CMA-ES, ARS, OpenAI-ES in water, 2 joints), limits (the torque per "
        "joint x density, the speed cap x torque in air and water), controls (random search, "
        "the paper's literal setting), robustness (all, under --variant NAME's physics, 10 "
        "trials by default); with --resume: the experiment's own when not given",
    )
    _scale_flags(xp)
    _physics_flags(xp)
    _grid_flags(xp)
    _cluster_flags(xp)
    _robustness_flags(xp)
    xp.set_defaults(func=cmd_experiment)


def _scale_flags(xp) -> None:
    """How big the experiment is, and how many processes and threads run it."""
    from evolution_node.config import EvolutionConfig

    # The flags of the experiment's request default to None: `fill_settings` takes a resumed
    # experiment's own values for those not given, else the defaults their help states.
    xp.add_argument(
        "--trials",
        type=positive_int,
        default=None,
        help="trials per condition (default 30, the paper's)",
    )
    field_flag(xp, EvolutionConfig, "generations", with_default=False, note=", per trial")
    field_flag(xp, EvolutionConfig, "population", with_default=False)
    xp.add_argument(
        "--jobs",
        type=positive_int,
        default=os.cpu_count() or 1,
        help="parallel trial processes (default: all cores; never more than trials to run)",
    )
    xp.add_argument(
        "--threads",
        type=positive_int,
        default=None,
        help="threads of each trial's evaluator, on the compiled MuJoCo world (the same "
        "results; default: the cores left per process, cores // processes)",
    )


def _physics_flags(xp) -> None:
    """The optimiser, the drag law, the engine and the physics variants."""
    from evolution_node.config import EvolutionConfig
    from fluid_sim_node import ENGINES, SimConfig
    from fluidfish_lab.grid import VARIANTS

    field_flag(xp, EvolutionConfig, "algorithm", with_default=False)
    field_flag(
        xp,
        SimConfig,
        "drag_model",
        with_default=False,
        help="drag law: pressure (per face) or paper (eq. 2 literally, the control)",
    )
    xp.add_argument(
        "--engine",
        choices=ENGINES,
        default=None,
        help="physics engine (default mujoco here, pybullet for the nodes: the same fish, fluid "
        "and "
        "servo law, within 0.03 mm for 2 and 3 joints; MuJoCo solves the 5-joint motors exactly "
        "and runs the grid about 5x faster; docs/model.md, 'Two engines')",
    )
    xp.add_argument(
        "--body",
        dest="bodies",
        action="append",
        type=file_text,
        default=None,
        metavar="FILE",
        help="a URDF body (fluidfish body check FILE): experiment bodies compares each one "
        "given against the built-in fish in water; experiment density runs one across the "
        "fluids",
    )
    for v in VARIANTS:  # the physics variants, each a flag (grid.VARIANTS declares them)
        xp.add_argument(
            "--" + v.name.replace("_", "-"),
            type=positive_float,
            default=None,
            metavar=v.unit,
            help=f"physics variant: {v.help} (folders named -{v.suffix}<value>)",
        )


def _grid_flags(xp) -> None:
    """What the grid holds beside the paper's conditions, its seed, where it goes and how."""
    from evolution_node.config import EvolutionConfig

    xp.add_argument(
        "--baselines",
        action="store_true",
        default=None,
        help="add CMA-ES and the paper's literal drag law (eq. 2) in water, 2 joints",
    )
    xp.add_argument(
        "--ppo",
        action="store_true",
        default=None,
        help="optimisers experiment: add PPO (stable-baselines3, `make rl-setup`) through the "
        "Gymnasium vector env; may be added on --resume",
    )
    xp.add_argument(
        "--densities",
        type=densities_arg,
        default=None,
        help="comma-separated fluid densities, kg/m^3, for the density grid "
        "(default Table 3's six)",
    )
    field_flag(
        xp, EvolutionConfig, "seed", with_default=False, note="; trial k is seeded from it and k"
    )
    xp.add_argument(
        "--out", default=None, help="experiment folder (default runs/experiment-<kind>-<UTC time>)"
    )
    xp.add_argument("--resume", action="store_true", help="continue the experiment in --out")
    xp.add_argument(
        "--via-ros",
        action="store_true",
        default=None,
        help="run each trial through the three nodes (fluidfish evolve, a ROS domain of its "
        "own); kept in experiment.json, so a resume runs the same way",
    )


def _cluster_flags(xp) -> None:
    """The trials on a Dask cluster."""
    cluster = xp.add_argument_group(
        "a Dask cluster (docs/cluster.md)",
        "trials as tasks of a running Dask scheduler, on workers started from this environment "
        "with `dask worker ADDRESS --nworkers N --nthreads 1`; the same results as a local run",
    )
    cluster.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="tcp://HOST:8786 or tls://HOST:8786"
    )
    cluster.add_argument(
        "--shared-out",
        choices=("auto", "yes", "no"),
        default="auto",
        help="whether --out is visible to the workers at the same path (auto: detected); "
        "shared, trials write in place and keep their per-generation state",
    )
    cluster.add_argument("--tls-ca-file", default=None, help="TLS: the cluster's CA certificate")
    cluster.add_argument("--tls-cert", default=None, help="TLS: this client's certificate")
    cluster.add_argument("--tls-key", default=None, help="TLS: this client's private key")


def _robustness_flags(xp) -> None:
    """The robustness study's variants."""
    from fluidfish_lab.grid import ROBUSTNESS

    xp.add_argument(
        "--variant",
        default=None,
        metavar="NAME",
        help="with robustness: the variant of the physics the grid runs under ("
        + ", ".join(v.name for v in ROBUSTNESS)
        + "; docs/replication)",
    )
    xp.add_argument(
        "--list-variants",
        action="store_true",
        help="print the robustness variants `make robustness` runs, one a line, and exit",
    )
