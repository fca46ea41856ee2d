"""How a node's parameters are declared: once, as dataclass fields, for every consumer.

Pure Python (no rclpy): `param_field` puts a parameter's description, range and choices into
the field's metadata; `check_fields` checks an instance against them, `param_specs` lists them
for the ROS declarations (fluidfish/node.py), `coerce_params` turns ROS values into field values.
The simulator, controller and evolution configs all declare their parameters this way.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

__all__ = [
    "ConfigError",
    "StartupError",
    "param_field",
    "ParamSpec",
    "param_specs",
    "check_fields",
    "coerce_params",
    "run_fields",
    "copied_fields",
]


class ConfigError(ValueError):
    """A parameter value the simulator cannot work with; the message names it."""


class StartupError(RuntimeError):
    """A file or folder a node was pointed at and cannot use (results folder, bag); one line."""


def param_field(
    default,
    description: str,
    bounds: tuple[float, float] | None = None,
    choices=None,
    run: bool = False,
    file_flag: str | None = None,
):
    """A dataclass field carrying what its ROS parameter declares (description, range, choices).
    run: a setting an evolution run owns (it sets it on every worker, records it, checks it on
    resume, and offers it as a flag): the run's declaration is composed of these.
    file_flag: a text parameter whose command-line flag is this one (e.g. "body") and takes a
    file whose text is the value (robot_description: --body FILE.urdf)."""
    return field(
        default=default,
        metadata={
            "description": description,
            "range": bounds,
            "choices": choices,
            "run": run,
            "file_flag": file_flag,
        },
    )


def run_fields(cls) -> tuple[str, ...]:
    """The names of the fields of `cls` that a run owns (declared with run=True), in order."""
    return tuple(f.name for f in fields(cls) if f.metadata.get("run"))


def copied_fields(cls, names, note: str = "") -> list[tuple]:
    """`(name, type, field)` of `cls`'s fields `names`, declared as there (default, range,
    choices; an optional float becomes 0.0 = unset, as its ROS parameter), for
    `dataclasses.make_dataclass`: a config composed of others' declarations."""
    out = []
    by_name = {f.name: f for f in fields(cls)}
    for name in names:
        f = by_name[name]
        default = 0.0 if f.default is None else f.default
        meta = dict(f.metadata, description=f.metadata.get("description", name) + note)
        out.append((name, type(default), field(default=default, metadata=meta)))
    return out


@dataclass(frozen=True)
class ParamSpec:
    """What a node declares for one config field (pure data; node.py turns it into a
    descriptor)."""

    name: str
    default: Any
    description: str
    range: tuple[float, float] | None
    choices: tuple[str, ...] | None


def check_fields(obj) -> None:
    """Check every field of config dataclass instance `obj` against what it declares: the type
    of its default (an int is fine for a float), its range and its choices. Raises ConfigError
    naming the first field that is wrong. One declaration (the field's metadata) serves this
    check, the ROS descriptors and the CLI."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        default = f.default if f.default is not MISSING else f.default_factory()
        if value is None and default is None:
            continue
        kind = type(default) if default is not None else float
        if kind is bool:
            ok = isinstance(value, bool)
        elif kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif kind is float:
            ok = (
                isinstance(value, (int, float))
                and not isinstance(value, bool)
                and math.isfinite(value)
            )
        elif kind is tuple:  # a string array
            ok = isinstance(value, tuple) and all(isinstance(v, str) for v in value)
        else:
            ok = isinstance(value, kind)
        if not ok:
            what = {float: "a finite number", tuple: "an array of strings"}.get(
                kind, kind.__name__
            )
            raise ConfigError(f"{f.name} must be {what}, got {value!r}")
        bounds, choices = f.metadata.get("range"), f.metadata.get("choices")
        if bounds is not None and kind in (int, float) and not bounds[0] <= value <= bounds[1]:
            raise ConfigError(f"{f.name} must be in [{bounds[0]:g}, {bounds[1]:g}], got {value!r}")
        if choices and value not in choices:
            raise ConfigError(f"{f.name} must be one of {', '.join(choices)}, got {value!r}")


def coerce_params(cls, values: dict) -> dict:
    """ROS parameter values for `cls`, with integers given for float fields made floats (users
    write `fluid_density:=1000`)."""
    floats = {
        f.name
        for f in fields(cls)
        if isinstance(f.default, float) or (f.default is None and f.metadata.get("range"))
    }
    arrays = {f.name for f in fields(cls) if isinstance(f.default, tuple)}
    return {
        k: float(v)
        if k in floats and isinstance(v, int) and not isinstance(v, bool)
        else tuple(v)
        if k in arrays and isinstance(v, list)
        else v
        for k, v in values.items()
    }


def param_specs(cls) -> list[ParamSpec]:
    """The ROS parameters mirroring the fields of config dataclass `cls`, in field order.

    An optional float field (default None) becomes a float parameter whose 0 means "unset".
    """
    specs = []
    for f in fields(cls):
        default = f.default if f.default is not MISSING else f.default_factory()
        if default is None:
            default = 0.0
        specs.append(
            ParamSpec(
                f.name,
                default,
                f.metadata.get("description", f.name),
                f.metadata.get("range"),
                f.metadata.get("choices"),
            )
        )
    return specs
