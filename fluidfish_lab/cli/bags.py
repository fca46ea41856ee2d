"""`fluidfish analyze` (bags or an experiment into figures), `fluidfish report` (the summaries
into REPLICATION.md) and `fluidfish replay` (a bag onto ROS topics, or re-simulated)."""

from __future__ import annotations

import sys
from pathlib import Path

from fluidfish.files import atomic_write

from .common import UserError, checked_domain, non_negative, positive_int
from .graph import foxglove_arguments

__all__ = ["register", "cmd_analyze", "cmd_report", "cmd_replay"]


def _read(path, raw=False):
    from fluidfish_lab.bags.reader import BagReadError, read_bag

    try:
        bag = read_bag(path, raw=raw)
    except BagReadError as exc:
        raise UserError(str(exc)) from None
    for p in bag.problems:
        print(f"fluidfish: warning: {bag.path}: {p}", file=sys.stderr)
    return bag


def cmd_analyze(args) -> int:
    """Bags -> figures, tables, GIFs; or an experiment folder -> the replication figures."""
    import json

    from fluidfish_lab.analysis.figures import analyze

    if len(args.bags) == 1 and (Path(args.bags[0]) / "experiment.json").is_file():
        from fluidfish_lab.analysis.replication_figures import experiment_figures
        from fluidfish_lab.analysis.summary import write_summary
        from fluidfish_lab.experiment.midrun import complete_mid_runs

        out = Path(args.bags[0])
        print(f"fluidfish analyze: the experiment in {out}", file=sys.stderr, flush=True)
        complete_mid_runs(out)  # trials finished before they recorded it
        # Of the first --trials only, the summary goes with the figures: the experiment's own
        # summary stays that of all its trials.
        dest = out if args.trials is None else Path(args.out)
        kind = json.loads((out / "experiment.json").read_text()).get("kind")
        try:
            if kind == "limits":  # its own figures: the verdicts per cell, the collapse
                from fluidfish_lab.analysis.limits import write_limits

                made = write_limits(out, Path(args.out))
            else:
                made = experiment_figures(out, Path(args.out), args.trials)
            write_summary(out, args.trials, dest)
        except OSError as exc:
            raise UserError(f"cannot write into --out {args.out}: {exc.strerror}") from None
        print(
            f"fluidfish analyze: {len(made)} experiment figures (and their CSVs) in {args.out}; "
            f"statistics in {dest / 'summary.md'}"
        )
        return 0
    if args.trials is not None:
        raise UserError("--trials selects trials of an experiment folder; these are bags")

    def log(line: str) -> None:
        print(f"fluidfish analyze: {line}", file=sys.stderr, flush=True)

    bags = []
    for k, p in enumerate(args.bags):  # said once read: a bag that cannot be is one line alone
        bags.append(_read(p))
        log(f"read {p} ({k + 1} of {len(args.bags)})")
    empty = [str(b.path) for b in bags if not b.messages.get("/generation_stats")]
    if empty:
        raise UserError(f"no finished generation in {', '.join(empty)}")
    out = Path(args.out)
    try:
        analyze(bags, out, gif=not args.no_gif, log=log)
    except OSError as exc:
        raise UserError(f"cannot write into --out {out}: {exc.strerror}") from None
    print(
        "fluidfish analyze: figures, tables (summary.md, "
        f"*.csv){'' if args.no_gif else ' and GIFs'} in {out}"
    )
    return 0


def cmd_report(args) -> int:
    """The experiments' summaries -> REPLICATION.md, through its template."""
    from fluidfish_lab.analysis.report import ReportError, render

    try:
        text = render(Path(args.docs), Path(args.template))
    except ReportError as exc:
        raise UserError(str(exc)) from None
    if args.check:
        try:
            current = Path(args.out).read_text()
        except OSError as exc:
            raise UserError(f"cannot read {args.out}: {exc.strerror}") from None
        if current != text:
            raise UserError(
                f"{args.out} is not what its template and summaries give; run `make "
                "replication-md`"
            )
        print(f"fluidfish report: {args.out} is up to date")
        return 0
    out = Path(args.out)
    try:
        atomic_write(out, text)
    except OSError as exc:
        raise UserError(f"cannot write {out}: {exc.strerror}") from None
    print(
        f"fluidfish report: {out} rendered from {args.template} and the summaries in {args.docs}"
    )
    return 0


def _resimulate(args) -> int:
    """`replay --resimulate`: the recorded genomes through the simulator again, the largest
    deviation from the recorded trajectories; exit 1 above 1e-9."""
    import json
    from dataclasses import asdict

    bag = _read(args.bag)
    if not bag.run:
        raise UserError(f"{args.bag} holds no run metadata to re-simulate with")
    from fluid_sim_node import PHYSICS_VERSION

    recorded = bag.run.get("physics_version", 1)
    if recorded != PHYSICS_VERSION:
        raise UserError(
            f"{args.bag} was recorded under physics version {recorded} "
            f"(drag model {bag.run.get('sim', {}).get('drag_model', '?')}); this is version "
            f"{PHYSICS_VERSION}, so a re-simulation cannot reproduce it"
        )
    from fluidfish_lab.bags.resimulate import resimulate

    try:
        result = resimulate(bag)
    except (ValueError, KeyError) as exc:  # a bag whose episodes do not fit its own metadata
        raise UserError(f"{args.bag} cannot be re-simulated: {exc}") from None
    print(json.dumps(asdict(result)))
    if result.episodes == 0:
        raise UserError(f"{args.bag} holds no recorded episode to re-simulate")
    if result.max_deviation > 1e-9:
        recorded_with = bag.run.get("versions", {}).get("fluidfish")
        print(
            f"fluidfish replay: the re-simulation deviates from the recording by "
            f"{result.max_deviation:.3g} (recorded with fluidfish {recorded_with}: other "
            "physics "
            "code or parameters?)",
            file=sys.stderr,
        )
        return 1
    return 0


def cmd_replay(args) -> int:
    """Publish a bag onto ROS topics, or re-simulate it."""
    if args.rate <= 0:
        raise UserError(f"--rate must be > 0, got {args.rate}")
    if not args.resimulate:
        checked_domain()  # before anything joins ROS (rclpy's own error is a page of DDS's)
    if args.resimulate:
        return _resimulate(args)
    bag = _read(args.bag, raw=True)
    if args.topics:
        unknown = sorted(set(args.topics) - set(bag.messages))
        if unknown:
            raise UserError(
                f"--topics: {', '.join(unknown)} not in the bag (it has "
                f"{', '.join(sorted(bag.messages))})"
            )
    from fluidfish_lab.bags.replay import Keys
    from fluidfish_lab.bags.replay.node import replay

    tty = sys.stderr.isatty()

    def progress(line: str) -> None:
        print(("\r" + line + "\x1b[K") if tty else line, end="" if tty else "\n", file=sys.stderr)
        sys.stderr.flush()

    server = _foxglove(args, bag) if args.foxglove is not None else None
    keys = Keys()
    try:
        n = replay(
            bag,
            rate=args.rate,
            loop=args.loop,
            topics=args.topics,
            wait_subscribers=args.wait_subscribers,
            log=lambda line: print(line, file=sys.stderr, flush=True),
            delay=args.delay,
            start_offset=args.start_offset,
            clock_hz=args.clock,
            start_paused=args.start_paused,
            progress=None if args.no_progress else progress,
            keys=keys,
            sink=None if server is None else server.log,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None
    finally:
        keys.close()
        if server is not None:
            server.close()
        if tty and not args.no_progress:
            print(file=sys.stderr)
    print(f"fluidfish replay: published {n} messages")
    return 0


def _foxglove(args, bag):
    """--foxglove: a Foxglove WebSocket server for the bag's topics, announced in one line."""
    from fluidfish_lab.probe.foxglove_server import LAYOUT, FoxgloveServer

    try:
        server = FoxgloveServer(args.foxglove, bag.types, host=args.foxglove_host)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    print(
        f"fluidfish replay: Foxglove WebSocket server on {server.url()} (the Foxglove app: "
        f"Open connection, Foxglove WebSocket; layout {LAYOUT})",
        file=sys.stderr,
        flush=True,
    )
    return server


def register(sub) -> None:
    """Add `analyze`, `report` and `replay` to the `fluidfish` subparsers."""
    _register_analyze(sub)
    _register_report(sub)
    _register_replay(sub)


def _register_analyze(sub) -> None:
    an = sub.add_parser(
        "analyze", help="bags -> the paper's figures, tables and a GIF (no ROS needed)"
    )
    an.add_argument(
        "bags", nargs="+", help="bag folders (one per condition), or one experiment folder"
    )
    an.add_argument("--out", required=True, help="folder for the figures and tables")
    an.add_argument("--no-gif", action="store_true", help="skip the animations")
    an.add_argument(
        "--trials",
        type=positive_int,
        default=None,
        metavar="K",
        help="of an experiment folder, only trials 0 ... K-1 of each condition (a comparison "
        "at equal scale); the summary then goes into --out",
    )
    an.set_defaults(func=cmd_analyze)


def _register_report(sub) -> None:
    rep = sub.add_parser(
        "report", help="REPLICATION.md from the experiments' summaries (after `analyze`)"
    )
    rep.add_argument(
        "--docs",
        default="docs/replication",
        help="folder of the summaries: full/, full-pybullet/ and the reduced run's "
        "(default %(default)s)",
    )
    rep.add_argument(
        "--template",
        default="docs/replication/REPLICATION.template.md",
        help="default %(default)s",
    )
    rep.add_argument("--out", default="REPLICATION.md", help="default %(default)s")
    rep.add_argument(
        "--check", action="store_true", help="only check that --out is up to date (exit 2 if not)"
    )
    rep.set_defaults(func=cmd_report)


def _register_replay(sub) -> None:
    rp = sub.add_parser("replay", help="publish a bag onto ROS topics (or --resimulate it)")
    rp.add_argument("bag")
    rp.add_argument(
        "--rate", type=float, default=1.0, help="speed factor (default 1: recorded timing)"
    )
    rp.add_argument("--loop", action="store_true")
    rp.add_argument("--topics", nargs="+", default=None)
    rp.add_argument(
        "--wait-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S s for a subscriber on every topic before starting",
    )
    rp.add_argument(
        "--delay", type=non_negative, default=0.0, metavar="S", help="sleep S s before playing"
    )
    rp.add_argument(
        "--start-offset",
        type=non_negative,
        default=0.0,
        metavar="S",
        help="start S s into the bag (its first message is 0)",
    )
    rp.add_argument(
        "--clock",
        type=non_negative,
        default=0.0,
        metavar="HZ",
        help="publish /clock at HZ with the bag time playing, instead of the bag's own /clock",
    )
    rp.add_argument(
        "--start-paused",
        action="store_true",
        help="start paused (on a terminal: space resumes, s or the right arrow steps)",
    )
    rp.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    foxglove_arguments(rp)
    rp.add_argument(
        "--resimulate",
        action="store_true",
        help="re-run the recorded genomes; print the largest deviation from the recording",
    )
    rp.set_defaults(func=cmd_replay)
