"""The `evolution_node` console script: Ctrl-C and SIGTERM held from the first line on
(fluidfish.lifecycle), then the node."""

from fluidfish.lifecycle import hold_signals, node_main


def main() -> int:
    hold_signals()
    return node_main("evolution_node.node", "evolution_node")()


def cli() -> int:
    """The `fluidfish` console script: the CLI, which delivers a held signal inside its own
    handling."""
    hold_signals()
    import sys

    from fluidfish.lifecycle import release_signals

    from .cli import main as run

    return run(sys.argv[1:], release=release_signals)
