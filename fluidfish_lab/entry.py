"""The `fluidfish` console script: Ctrl-C and SIGTERM held from the first line on
(fluidfish.lifecycle), then the CLI, which delivers a held signal inside its own handling."""

import sys

from fluidfish.lifecycle import hold_signals, release_signals


def cli() -> int:
    hold_signals()
    from .cli import main as run

    return run(sys.argv[1:], release=release_signals)
