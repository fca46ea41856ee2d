"""`fluidfish bench` (speed ratios) and `fluidfish soak` (many episodes, memory watched)."""

from __future__ import annotations

import sys

from fluidfish.lifecycle import sigterm_raises

from .common import Terminated, positive_float, positive_int

__all__ = ["register", "cmd_bench", "cmd_soak"]


def cmd_bench(args) -> int:
    if args.record is None:
        return _bench(args)
    return _recorded(args)


def _recorded(args) -> int:
    """The benchmark, its printed report also written to `--record FILE` with the machine's
    facts (written only when the benchmark ends; an interrupted one leaves the old record)."""
    import time
    from pathlib import Path

    from fluidfish.files import atomic_write
    from fluidfish_lab.bench.record import Tee, machine, render

    path = Path(args.record)
    if not path.parent.is_dir():
        print(
            f"fluidfish bench: error: --record {path}: no folder {path.parent} to write it in",
            file=sys.stderr,
        )
        return 2
    root = Path(__file__).resolve().parents[2]
    facts, started = machine(root), time.time()
    tee = Tee(sys.stdout)
    sys.stdout = tee
    try:
        code = _bench(args)
    finally:
        sys.stdout = tee.stream
    command = "fluidfish " + " ".join(sys.argv[1:])
    atomic_write(path, render(tee.text, facts, command, started, time.time()))
    print(f"fluidfish bench: the report is in {path}", file=sys.stderr)
    return code


def _bench(args) -> int:
    from fluidfish_lab.bench import measure as bench

    if args.substeps_table:
        return bench.substeps_table()
    if args.engine_ceiling:
        return bench.ceiling_rows(2 if args.quick else 3)
    if args.ros:
        return bench.ros_rows(args.quick)
    if args.lockstep_breakdown:
        return bench.breakdown_rows()
    if args.cluster:
        return bench.cluster_rows(2 if args.quick else 3)
    return bench.main(args.quick)


def cmd_soak(args) -> int:
    """`fluidfish soak`: see fluidfish_lab/bench/soak.py."""
    from fluidfish_lab.bench.soak import soak

    print(
        f"fluidfish soak: {args.episodes} episodes of {args.steps} steps x {args.population} fish "
        "through the three nodes",
        flush=True,
    )
    with sigterm_raises():
        try:
            result = soak(
                args.episodes,
                args.steps,
                args.population,
                progress=lambda ep: print(f"  episode {ep}/{args.episodes}", flush=True),
            )
        except (KeyboardInterrupt, Terminated) as exc:
            print("fluidfish soak: interrupted; every node stopped", file=sys.stderr)
            return 130 if isinstance(exc, KeyboardInterrupt) else 143
    print(result.report(args.max_growth_mb), flush=True)
    return 0 if result.ok(args.max_growth_mb) else 1


def register(sub) -> None:
    """Add `soak` and `bench` to the `fluidfish` subparsers."""
    _register_soak(sub)
    _register_bench(sub)


def _register_soak(sub) -> None:
    so = sub.add_parser(
        "soak", help="many episodes through the three nodes, memory watched, no process left"
    )
    so.add_argument(
        "--episodes",
        type=positive_int,
        default=300,
        help="episodes (one generation each; default 300)",
    )
    so.add_argument(
        "--steps", type=positive_int, default=300, help="steps per episode (default 300)"
    )
    so.add_argument(
        "--population", type=positive_int, default=4, help="fish per episode (default 4)"
    )
    so.add_argument(
        "--max-growth-mb",
        type=positive_float,
        default=10.0,
        help="allowed resident-memory growth per process after the warm-up, MB per 100 episodes",
    )
    so.set_defaults(func=cmd_soak)


def _register_bench(sub) -> None:
    be = sub.add_parser("bench", help="benchmarks: ratios measured side by side in one run")
    be.add_argument("--quick", action="store_true", help="fewer repetitions")
    be.add_argument(
        "--substeps-table",
        action="store_true",
        help="the table the default substeps were chosen from (drift, accuracy, cost)",
    )
    be.add_argument(
        "--engine-ceiling",
        action="store_true",
        help="only the MuJoCo world against MuJoCo's raw stepping, on 1 and 2 cores",
    )
    be.add_argument(
        "--ros",
        action="store_true",
        help="only section 3: the ROS path against its goals (nodes vs in-process, the lockstep "
        "vs the transport floor, 2 worker pairs vs 1)",
    )
    be.add_argument(
        "--lockstep-breakdown",
        action="store_true",
        help="only where a lockstep step's time goes, from the nodes' trace points "
        "(FLUIDFISH_TRACE)",
    )
    be.add_argument(
        "--cluster",
        action="store_true",
        help="only the experiment on two Dask workers against --jobs 2 (a local cluster)",
    )
    be.add_argument(
        "--record",
        metavar="FILE",
        help="also write the report to FILE (markdown) under the machine, date and commit it "
        "was measured on: `make bench` keeps docs/bench.md",
    )
    be.set_defaults(func=cmd_bench)
