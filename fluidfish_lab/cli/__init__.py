"""fluidfish: evolve swimming fish, run the paper's experiments, analyse and replay their bags.

One module a subcommand: episode, evolve and worker, experiment, analyze and replay (bags),
soak and bench, the inspection verbs node, topic, param and bag (graph), and body.

Every user error ends in one line on stderr, `fluidfish <command>: error: <reason>`, and exit 2;
tracebacks are for bugs.
"""

from __future__ import annotations

import sys

from . import bags, bench, body, episode, evolve, experiment, graph
from .common import Parser, UserError

__all__ = ["main", "build_parser", "UserError"]


def build_parser() -> Parser:
    from importlib.metadata import PackageNotFoundError, version

    parser = Parser(prog="fluidfish", description=__doc__.splitlines()[0])
    try:
        mine = version("fluidfish")
    except PackageNotFoundError:  # a checkout run without its install (`make setup`)
        mine = "unknown (not installed)"
    parser.add_argument("--version", action="version", version=f"fluidfish {mine}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for module in (episode, evolve, experiment, bags, bench, graph, body):
        module.register(sub)
    return parser


def main(argv: list[str] | None = None, release=None) -> int:
    """Entry point of the `fluidfish` console script. `release`: delivers a Ctrl-C or SIGTERM
    held while the imports ran (evolution_node/entry.py, fluidfish.lifecycle), inside the handling
    below."""
    from fluidfish.lifecycle import dump_stacks_on, sigterm_raises

    from .common import Terminated

    parser = build_parser()
    args = parser.parse_args(argv)
    dump_stacks_on()  # `kill -USR1 <pid>`: every thread's Python stack, for a run that seems stuck
    with sigterm_raises():
        try:
            if release is not None:
                release()
            return int(args.func(args) or 0)
        except UserError as exc:
            print(f"fluidfish {args.command}: error: {exc}", file=sys.stderr)
            return 2
        except (KeyboardInterrupt, Terminated) as exc:
            print(f"fluidfish {args.command}: interrupted", file=sys.stderr)
            return 130 if isinstance(exc, KeyboardInterrupt) else 143
        except BrokenPipeError:
            return _closed_stdout()


def _closed_stdout() -> int:
    """The reader of stdout went away (`fluidfish topic echo ... | head -n 1`): end quietly,
    as a shell tool does, with 141 (128 + SIGPIPE). Python's exit would flush stdout again and
    print the same error, so stdout is pointed at /dev/null first."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except OSError:
        pass
    return 141
