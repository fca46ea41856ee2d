"""What the console-script entry points (`<package>/entry.py`: `fluid_sim_node`,
`controller_node`, `evolution_node`, `fluidfish`) do first: Ctrl-C and SIGTERM are held from
their first line on, while the heavy imports and
the node's start-up run, and delivered once the process can take them cleanly (a node: once
rclpy's own handlers are installed and the node is built, `fluidfish.node.run_node`; the CLI:
inside its command loop). Without this, a signal in the first second of a process landed in an
import (a KeyboardInterrupt traceback) or in rclpy's start-up (seen: `terminate called without
an active exception`, exit -6).
"""
from __future__ import annotations

import signal
import sys

__all__ = ["hold_signals", "release_signals", "fluid_sim", "controller", "evolution", "cli"]

_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def hold_signals() -> None:
    """Keep Ctrl-C and SIGTERM pending (threads started meanwhile inherit the mask)."""
    signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)


def release_signals() -> None:
    """Deliver a held Ctrl-C or SIGTERM now, to whatever handler is installed."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)


# The launchers live here, in the one package whose __init__ imports nothing heavy: a
# launcher inside a node package would run that package's __init__ (PyBullet, NumPy, rclpy
# types) before it could hold anything.
def fluid_sim() -> int:
    hold_signals()
    from fluid_sim_node.node import main
    return main()


def controller() -> int:
    hold_signals()
    from controller_node.node import main
    return main()


def evolution() -> int:
    hold_signals()
    from evolution_node.node import main
    return main()


def cli() -> int:
    hold_signals()
    from evolution_node.cli import main
    return main(sys.argv[1:], release=release_signals)
