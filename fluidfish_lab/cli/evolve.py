"""`fluidfish evolve` (sim/controller pairs and the evolution node as processes) and
`fluidfish worker` (one pair in a namespace, for an evolution node elsewhere)."""

from __future__ import annotations

import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from fluidfish.lifecycle import sigterm_raises
from fluidfish.process import NodeProcesses, node_command

from .common import (
    Terminated,
    UserError,
    checked_domain,
    field_flag,
    me,
    positive_int,
    with_body_joints,
)

__all__ = ["register", "cmd_evolve", "cmd_worker"]

#: s between two looks at the started nodes
POLL_S = 0.1


def effective_run(params_file: str | None, given: dict):
    """The evolution node's settings as it will see them: its defaults, then the params file's
    values for it (`/**`, `/**/evolution`, `evolution` or `/evolution`), then the flags given."""
    from evolution_node.config import EvolutionConfig

    values = params_file_values(params_file)
    values.update(given)
    known = set(EvolutionConfig.__dataclass_fields__)
    try:
        return EvolutionConfig(**{k: v for k, v in values.items() if k in known})
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from None


def params_file_values(params_file: str | None) -> dict:
    """The values a params file gives the evolution node (`/**`, `/**/evolution`, `evolution`
    or `/evolution`, in that order)."""
    import yaml

    values: dict = {}
    if params_file:
        try:
            data = yaml.safe_load(Path(params_file).read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise UserError(f"--params-file {params_file}: {exc}".splitlines()[0]) from None
        for key in ("/**", "/**/evolution", "evolution", "/evolution"):
            section = data.get(key) if isinstance(data, dict) else None
            if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
                values.update(section["ros__parameters"])
    return values


def saved_settings(out: Path, flags: dict, params_file: str | None) -> dict:
    """For `--resume`: the run's own settings (OUT/config.json) for every run setting that no
    flag and no params file gives, so that `--resume --out DIR`, as the interrupted run prints
    it, continues any run; what is given is still checked against the run by the node."""
    saved = _run_config(out)
    from_file = params_file_values(params_file)
    return {
        k: saved[k] for k, v in flags.items() if v is None and k not in from_file and k in saved
    }


def _run_config(out: Path) -> dict:
    from evolution_node.results import ResultsError, RunFolder

    try:
        return RunFolder(out).config()
    except ResultsError as exc:
        raise UserError(str(exc)) from None


def _resume_bag(args, out: Path) -> None:
    """--resume without --bag continues the run's own bag (OUT/config.json), as its recording
    settings: `--resume --out DIR`, as an interrupted run prints it, continues a run with a bag
    too (the node checks a --bag given against the run's)."""
    saved = _run_config(out)
    if args.bag is None and saved.get("bag"):
        args.bag = saved["bag"]
        for name in ("bag_storage", "record_every", "watch_rate"):
            if getattr(args, name) is None and name in saved:
                setattr(args, name, saved[name])


def finished_generations(out: Path) -> int:
    from evolution_node.results import RunFolder

    return RunFolder(out).finished()


def _discovery_env() -> dict:
    """The environment the nodes are started in: the user's, with discovery kept on this
    machine unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise."""
    checked_domain()
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


def _results_folder(args) -> Path:
    """--out (a new folder under runs/ when not given), checked against --resume: a run is
    continued only from its own results, and earlier results are never overwritten."""
    from evolution_node.results import RunFolder

    out = (
        Path(args.out)
        if args.out
        else Path("runs") / datetime.now(timezone.utc).strftime("evolve-%Y%m%dT%H%M%SZ")
    )
    if args.resume:
        if args.out is None or not RunFolder(out).is_run():
            raise UserError(
                f"--resume needs --out, the results folder of the run to continue "
                f"({out / 'config.json'} not found)"
            )
    elif out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(
            f"--out {out} already exists and is not empty; choose another folder "
            "(earlier results are never overwritten), or continue it with --resume"
        )
    return out


def _run_flags(args, out: Path, spaces: list[str]) -> dict:
    """The evolution node's parameters from the flags given: the run's settings as declared (on
    --resume, the run's own for every one not given), the bag's, the workers'."""
    from evolution_node.config import RUN_SETTINGS

    flags = {name: getattr(args, name) for name in RUN_SETTINGS}  # the run's settings, as declared
    if args.resume:
        flags.update(saved_settings(out, flags, args.params_file))
        _resume_bag(args, out)
    if args.bag is not None:
        bag = Path(args.bag)
        if bag.exists() and not args.resume:
            raise UserError(
                f"--bag {bag} already exists; choose another path (bags are never overwritten)"
            )
        flags.update(
            bag=str(bag.resolve()),
            bag_storage=args.bag_storage,
            record_every=args.record_every,
            watch_rate=args.watch_rate,
        )
    elif args.watch_rate:
        raise UserError("--watch-rate paces the recorded episode streams (best/*): it needs --bag")
    if args.workers > 1:
        flags["workers"] = "[" + ",".join(spaces) + "]"
    if args.resume:
        flags["resume"] = "true"
    return {k: v for k, v in flags.items() if v is not None}


def _body_params(given: dict) -> list[str]:
    """The evolution node's robot_description (a URDF's text: no `-p name:=value` carries it
    whole) as a parameters file of its own, for this process's lifetime (the node records it in
    config.json, which a --resume reads)."""
    if not given.get("robot_description"):
        return []
    import atexit
    import shutil
    import tempfile

    import yaml

    folder = Path(tempfile.mkdtemp(prefix="fluidfish-body-"))
    atexit.register(shutil.rmtree, folder, True)
    path = folder / "body.params.yaml"
    params = {"robot_description": given["robot_description"]}
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    return ["--params-file", str(path)]


def cmd_evolve(args) -> int:
    """Start N fluid_sim/ann_controller pairs and the evolution node; wait for the run."""
    if args.params_file is not None and not Path(args.params_file).is_file():
        raise UserError(f"--params-file {args.params_file} does not exist")
    out = _results_folder(args)
    spaces = [f"/w{k}" for k in range(args.workers)] if args.workers > 1 else [""]
    given = with_body_joints(_run_flags(args, out, spaces), args.joints)
    evo = [a for k, v in given.items() if k != "robot_description" for a in ("-p", f"{k}:={v}")]
    evo += ["-p", f"out_dir:={out.resolve()}"] + _body_params(given)
    run = effective_run(
        args.params_file,
        {k: (tuple(spaces) if k == "workers" else v) for k, v in given.items() if k != "resume"},
    )
    if args.workers > run.population:
        raise UserError(
            f"--workers {args.workers} for a population of {run.population}: at most one worker a "
            "genome"
        )
    common = ["--params-file", str(Path(args.params_file).resolve())] if args.params_file else []
    env = _discovery_env()
    print(
        f"fluidfish evolve: {run.algorithm}, {run.generations} generations x {run.population}, "
        f"seed {run.seed}, rho = {run.fluid_density} kg/m^3, {run.joints} joints, {args.workers} "
        "worker(s); "
        f"results in {out}"
        + (f" (resumed after generation {finished_generations(out)})" if args.resume else ""),
        flush=True,
    )
    with sigterm_raises():
        try:
            with NodeProcesses() as procs:
                pairs = _start_pairs(procs, spaces, common, env)
                evo_p = procs.start(
                    "evolution",
                    node_command("evolution_node") + ["--ros-args"] + common + evo,
                    env,
                )
                rc = _supervise(procs, pairs, evo_p, several=len(spaces) > 1)
        except (KeyboardInterrupt, Terminated) as exc:
            return _interrupted(args, out, run, 130 if isinstance(exc, KeyboardInterrupt) else 143)
    return _ended(rc, out, run, args.bag)


def _supervise(procs, pairs, evo_p, several: bool) -> int | None:
    """Wait for the evolution node's exit code. A pair that exits stops the run (None: said),
    unless there are several workers: the evolution node then hands its share to the others."""
    lost: set = set()
    while (rc := evo_p.poll()) is None:
        for name, p in pairs:
            if p.poll() is None or name in lost:
                continue
            lost.add(name)
            if not several:
                procs.stop()
                print(
                    f"fluidfish evolve: error: {name} exited with code {p.returncode}; run "
                    "stopped",
                    file=sys.stderr,
                )
                return None
            print(
                f"fluidfish evolve: warning: {name} exited with code {p.returncode}; its "
                "worker's genomes go to the others",
                file=sys.stderr,
                flush=True,
            )
        time.sleep(POLL_S)
    return rc


def _interrupted(args, out: Path, run, code: int) -> int:
    """Ctrl-C or SIGTERM: every node stopped; what was kept, and the command that continues."""
    from evolution_node.results import RunFolder, generation_count

    done = finished_generations(out)
    if RunFolder(out).is_run():
        workers = f" --workers {args.workers}" if args.workers > 1 else ""
        what = (
            f"the finished generations are in {out} (continue with: {me()} evolve "
            f"--resume --out {out}{workers})"
        )
    else:
        what = "nothing was written (start it again with the same command)"
    print(
        f"fluidfish evolve: interrupted {generation_count(done, run.generations)}; every "
        f"node stopped; {what}",
        file=sys.stderr,
    )
    return code


def _ended(rc: int | None, out: Path, run, bag) -> int:
    """The command's exit code and last line for the evolution node's exit code `rc` (None: a
    pair exited and stopped the run, already said)."""
    from evolution_node.results import generation_count

    if rc is None:
        return 1
    if rc in (130, 143, -2, -15):
        print(
            f"fluidfish evolve: the evolution node was interrupted "
            f"{generation_count(finished_generations(out), run.generations)}; results in {out}",
            file=sys.stderr,
        )
        return 130 if rc in (130, -2) else 143
    if rc != 0:
        print(
            f"fluidfish evolve: error: the evolution node failed (exit code {rc}); see its log "
            "above",
            file=sys.stderr,
        )
        return 1
    print(
        f"fluidfish evolve: done. Results: {out}/generations.csv (one row per generation), "
        f"{out}/best_genome.json" + (f", bag {bag}" if bag else "") + ". Watch the best swim: "
        f"{me()} episode --genome {out}/best_genome.json --gif {out}/best.gif",
        flush=True,
    )
    return 0


def _start_pairs(procs, spaces: list[str], common: list[str], env: dict) -> list:
    """A fluid_sim and an ann_controller in each namespace ('' = the root); [(name, process)]."""
    pairs = []
    for ns in spaces:
        remap = ["-r", f"__ns:={ns}"] if ns else []
        for exe, node in (("fluid_sim_node", "fluid_sim"), ("controller_node", "ann_controller")):
            name = f"{ns}/{node}" if ns else node
            pairs.append(
                (name, procs.start(name, node_command(exe) + ["--ros-args"] + remap + common, env))
            )
    return pairs


def cmd_worker(args) -> int:
    """One fluid_sim/ann_controller pair in a namespace, for an evolution node elsewhere."""
    ns = "/" + args.namespace.strip("/")
    if ns == "/" or not all(
        part.replace("_", "a").isalnum() and not part[0].isdigit()
        for part in ns.strip("/").split("/")
    ):
        raise UserError(
            f"--namespace {args.namespace!r} is not a ROS namespace (letters, digits and _, "
            "each part starting with a letter or _, e.g. w3)"
        )
    if args.params_file is not None and not Path(args.params_file).is_file():
        raise UserError(f"--params-file {args.params_file} does not exist")
    common = ["--params-file", str(Path(args.params_file).resolve())] if args.params_file else []
    checked_domain()
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    domain = env.get("ROS_DOMAIN_ID", "0")
    reach = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET (the Jazzy default)")
    print(
        f"fluidfish worker: {ns}/fluid_sim and {ns}/ann_controller in ROS_DOMAIN_ID {domain}, "
        "discovery "
        f"{reach}; add {ns} to the evolution node's workers. Ctrl-C stops them.",
        flush=True,
    )
    with sigterm_raises():
        try:
            with NodeProcesses() as procs:
                pairs = _start_pairs(procs, [ns], common, env)
                while True:
                    for name, p in pairs:
                        if p.poll() is not None:
                            print(
                                f"fluidfish worker: error: {name} exited with code "
                                f"{p.returncode}; worker stopped",
                                file=sys.stderr,
                            )
                            return 1
                    time.sleep(POLL_S)
        except (KeyboardInterrupt, Terminated) as exc:
            print(f"fluidfish worker: {ns} stopped", file=sys.stderr)
            return 130 if isinstance(exc, KeyboardInterrupt) else 143


def register(sub) -> None:
    """Add `evolve` and `worker` to the `fluidfish` subparsers."""
    ev = sub.add_parser("evolve", help="run the three ROS 2 nodes together and evolve a fish")
    # Defaults None: a flag not given leaves the value to --params-file, else the node's default
    # (explicit flag > params file > default; tests/test_cli.py checks the order).
    from evolution_node.config import RUN_SETTINGS, EvolutionConfig

    for name in RUN_SETTINGS:  # every setting a run owns, as the cores declare it
        field_flag(ev, EvolutionConfig, name, with_default=False)
    ev.add_argument("--out", default=None, help="results folder (default runs/evolve-<UTC time>)")
    ev.add_argument("--bag", default=None, help="record the run into this new rosbag2 bag")
    field_flag(ev, EvolutionConfig, "bag_storage", with_default=False)
    field_flag(ev, EvolutionConfig, "record_every", with_default=False)
    field_flag(ev, EvolutionConfig, "watch_rate", with_default=False)
    ev.add_argument(
        "--params-file",
        default=None,
        help="ROS 2 YAML parameters for the nodes (the rest); "
        "with --workers > 1 the pairs are /w0/fluid_sim, ...: key them /**/fluid_sim or /**",
    )
    ev.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="sim/controller pairs (in /w0, /w1, ... when more than 1) sharing each generation",
    )
    ev.add_argument(
        "--resume",
        action="store_true",
        help="continue the interrupted run in --out (and its --bag) with the same settings",
    )
    ev.set_defaults(func=cmd_evolve)

    wk = sub.add_parser(
        "worker",
        help="one sim/controller pair in a namespace, for an evolution node "
        "on this or another host",
    )
    wk.add_argument(
        "--namespace", required=True, help="e.g. w3: the pair is /w3/fluid_sim, /w3/ann_controller"
    )
    wk.add_argument("--params-file", default=None, help="ROS 2 YAML parameters for the two nodes")
    wk.set_defaults(func=cmd_worker)
