"""The `evolution_node` console script: Ctrl-C and SIGTERM held from the first line on
(fluidfish.lifecycle), then the node."""

from fluidfish.lifecycle import hold_signals, node_main


def main() -> int:
    hold_signals()
    return node_main("evolution_node.node", "evolution_node")()
