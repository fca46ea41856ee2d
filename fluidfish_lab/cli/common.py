"""What every `fluidfish` subcommand shares: the one-line user error, the argument types, the
parser that prints one line, SIGTERM as an exception, and the physics flags."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

from fluidfish.lifecycle import Terminated, raise_terminated

__all__ = [
    "UserError",
    "Parser",
    "Terminated",
    "raise_terminated",
    "positive_float",
    "positive_int",
    "field_flag",
]


class UserError(Exception):
    """A mistake of the user's, reported as one line."""


def me() -> str:
    """`fluidfish` as the user can type it in a printed hint: the bare name where it is on PATH
    (and is this program), else the path this process was started by (.venv/bin/fluidfish
    after `make demo`, which puts nothing on PATH)."""
    import os
    import shutil

    argv0 = sys.argv[0] if sys.argv and sys.argv[0] else "fluidfish"
    found = shutil.which("fluidfish")
    try:
        if found and os.path.samefile(found, argv0):
            return "fluidfish"
    except OSError:
        pass
    return argv0 if os.path.sep in argv0 else "fluidfish"


def checked_domain() -> None:
    """The user's ROS_DOMAIN_ID, checked before anything joins ROS (one line if it is not one)."""
    import os

    from fluidfish.domain import domain_id_problem

    problem = domain_id_problem(os.environ.get("ROS_DOMAIN_ID"))
    if problem:
        raise UserError(problem)


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        self.exit(2, f"{self.prog}: error: {message}\n")


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text}")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def file_text(path: str) -> str:
    """The text of the file `path` (a flag's value), or argparse's one-line error."""
    try:
        return Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise argparse.ArgumentTypeError(
            f"cannot read {path}: {getattr(exc, 'strerror', None) or exc}"
        ) from None


def with_body_joints(values: dict, joints_given) -> dict:
    """`values` (a run's settings) with `joints` counted from its robot_description when the
    joints were not given; a body the engines cannot take is a UserError in one line."""
    text = values.get("robot_description")
    if not text:
        return values
    from fluid_sim_node import SimConfig
    from fluidfish.params import ConfigError

    try:
        counted = SimConfig().with_body(text).joints
    except ConfigError as exc:
        raise UserError(f"--body: {str(exc).removeprefix('robot_description: ')}") from None
    if joints_given is not None and joints_given != counted:
        raise UserError(f"--joints {joints_given} but the --body fish has {counted} joints")
    return {**values, "joints": counted}


def _file_flag(parser, spec, flag: str, with_default: bool, text: str):
    """field_flag of a text parameter read from a file (param_field's file_flag)."""
    return parser.add_argument(
        flag,
        dest=spec.name,
        type=file_text,
        default=spec.default if with_default else None,
        metavar="FILE",
        help=f"a file whose text is {spec.name}: {text}".replace("%", "%%"),
    )


def field_flag(
    parser,
    cls,
    name: str,
    with_default: bool = True,
    flag: str | None = None,
    help: str | None = None,
    note: str = "",
):
    """A `--flag` for the parameter `name` of config dataclass `cls`, generated from its one
    declaration (fluidfish/params.py): its type, its range or choices (checked here, with the
    same words as the node), its description as help (plus `note`), its default (or None, to
    leave the value to a params file and the node)."""
    from fluidfish.params import param_specs

    (spec,) = [s for s in param_specs(cls) if s.name == name]
    (declared,) = [f for f in dataclasses.fields(cls) if f.name == name]
    if declared.metadata.get("file_flag"):  # a text read from a file: --body FILE
        flag = flag or "--" + declared.metadata["file_flag"]
        return _file_flag(parser, spec, flag, with_default, (help or spec.description) + note)
    flag = flag or "--" + name.replace("_", "-")
    default = spec.default if with_default else None
    # argparse formats help with %: a declaration's "~1 %" would break --help.
    text = ((help or spec.description) + note + f" (default {spec.default})").replace("%", "%%")
    if spec.choices:
        return parser.add_argument(flag, choices=spec.choices, default=default, help=text)
    kind = type(spec.default)
    if kind is bool:  # true/false, as ROS reads a boolean parameter
        words = {"true": True, "false": False, "1": True, "0": False, "yes": True, "no": False}

        def boolean(value_text: str) -> bool:
            if value_text.lower() not in words:
                raise argparse.ArgumentTypeError(f"{value_text!r} is not true or false")
            return words[value_text.lower()]

        boolean.__name__ = "bool"
        return parser.add_argument(
            flag, type=boolean, default=default, metavar="true|false", help=text
        )
    low, high = spec.range if spec.range else (-math.inf, math.inf)

    def check(value_text: str):
        try:
            value = kind(value_text) if kind is int else float(value_text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{value_text!r} is not {'an integer' if kind is int else 'a number'}"
            ) from None
        if not (math.isfinite(value) and low <= value <= high):
            raise argparse.ArgumentTypeError(f"must be in [{low:g}, {high:g}], got {value_text}")
        return value

    check.__name__ = kind.__name__
    return parser.add_argument(flag, type=check, default=default, help=text)
