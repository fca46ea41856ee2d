"""fluidfish: evolve swimming fish, run the paper's experiments, analyse and replay their bags.

One module a subcommand: episode, evolve and worker, experiment, analyze and replay (bags),
soak and bench, and the inspection verbs node, topic, param and bag (graph).

Every user error ends in one line on stderr, `fluidfish <command>: error: <reason>`, and exit 2;
tracebacks are for bugs.
"""

from __future__ import annotations

import sys

from . import bags, bench, episode, evolve, experiment, graph
from .common import Parser, UserError

__all__ = ["main", "build_parser", "UserError"]


def build_parser() -> Parser:
    parser = Parser(prog="fluidfish", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for module in (episode, evolve, experiment, bags, bench, graph):
        module.register(sub)
    return parser


def main(argv: list[str] | None = None, release=None) -> int:
    """Entry point of the `fluidfish` console script. `release`: delivers a Ctrl-C or SIGTERM
    held while the imports ran (evolution_node/entry.py, fluidfish.lifecycle), inside the handling
    below."""
    import signal

    from .common import Terminated, raise_terminated

    parser = build_parser()
    args = parser.parse_args(argv)
    # `kill -USR1 <pid>` prints every thread's Python stack to stderr: for a run that seems stuck.
    import faulthandler

    faulthandler.register(signal.SIGUSR1, all_threads=True)
    try:
        signal.signal(signal.SIGTERM, raise_terminated)
        if release is not None:
            release()
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"fluidfish {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Terminated) as exc:
        print(f"fluidfish {args.command}: interrupted", file=sys.stderr)
        return 130 if isinstance(exc, KeyboardInterrupt) else 143
