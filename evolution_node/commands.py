"""Subcommands of `fluidfish` beyond `episode`; each registers itself on the parser."""
from __future__ import annotations


def register(sub, positive_int, positive_float) -> None:
    """Add this module's subcommands to the `fluidfish` subparsers."""
    return None
