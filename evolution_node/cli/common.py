"""What every `fluidfish` subcommand shares: the one-line user error, the argument types, the
parser that prints one line, SIGTERM as an exception, and the physics flags."""
from __future__ import annotations

import argparse
import math

__all__ = ["UserError", "Parser", "Terminated", "raise_terminated", "positive_float", "positive_int",
           "add_physics_flags"]


class UserError(Exception):
    """A mistake of the user's, reported as one line."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        self.exit(2, f"{self.prog}: error: {message}\n")


class Terminated(Exception):
    """SIGTERM arrived (raised from the handler `fluidfish` installs)."""


def raise_terminated(signum, frame):
    raise Terminated()


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def add_physics_flags(parser, with_defaults: bool = True) -> None:
    """--drag-model, --substeps, --max-torque: the physics choices of `episode` and `evolve`,
    with the simulator's defaults (or None, to leave them to a params file)."""
    from fluid_sim_node import DRAG_MODELS, SimConfig

    d = (lambda v: v) if with_defaults else (lambda v: None)
    parser.add_argument("--drag-model", choices=DRAG_MODELS, default=d(SimConfig.drag_model),
                        help=f"default {SimConfig.drag_model}; paper = eq. 2 literally (the control)")
    parser.add_argument("--substeps", type=positive_int, default=d(SimConfig.substeps),
                        help=f"engine steps per 1/60 s control step (default {SimConfig.substeps})")
    parser.add_argument("--max-torque", type=float, default=d(SimConfig.max_torque),
                        help=f"joint torque limit, N m (default {SimConfig.max_torque})")
