"""The `fluid_sim_node` console script: Ctrl-C and SIGTERM held from the first line on
(fluidfish.lifecycle), then the node."""

from fluidfish.lifecycle import hold_signals


def main() -> int:
    hold_signals()
    from .node import main as run

    return run()
