"""Inspecting a running system from the project's own CLI, for a user without a ROS desktop:
`fluidfish node|topic|param ...` mirror the `ros2` verbs and their output (`probe.node`, the
one module here that speaks ROS), `fluidfish bag info` mirrors `ros2 bag info` (`probe.baginfo`).

This module holds what needs no ROS: messages as the YAML `ros2 topic echo` prints, parameter
values as `ros2 param get` prints them (their parsing and reading are rclpy.parameter's own,
in `probe.node`, as `ros2 param` uses them).
"""

from __future__ import annotations

import array
import math

import yaml

from fluidfish.interfaces import message_class

__all__ = [
    "message_to_yaml",
    "message_field",
    "describe_value",
    "message_class",
    "TYPE_NAMES",
]

#: rcl_interfaces/msg/ParameterType's numbers, as `ros2 param describe` names them.
TYPE_NAMES = {
    0: "not set",
    1: "boolean",
    2: "integer",
    3: "double",
    4: "string",
    5: "byte array",
    6: "boolean array",
    7: "integer array",
    8: "double array",
    9: "string array",
}
_GET_PREFIX = {  # `ros2 param get`'s words for each type
    1: "Boolean value is",
    2: "Integer value is",
    3: "Double value is",
    4: "String value is",
    5: "Byte values are",
    6: "Boolean values are",
    7: "Integer values are",
    8: "Double values are",
    9: "String values are",
}


def _plain(value):
    """A message (or a field's value) as plain Python: dicts in field order, lists, numbers."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: _plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple, array.array)) or type(value).__name__ == "ndarray":
        return [_plain(v) for v in value]
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if hasattr(value, "item") and not isinstance(value, (str, int, float, bool)):
        return value.item()  # numpy scalars
    if isinstance(value, float) and math.isnan(value):
        return float("nan")
    return value


def message_field(message, path: str | None):
    """The field `path` (dotted, as `ros2 topic echo --field`) of `message`; ValueError naming
    the fields there if one is not."""
    value = message
    for part in (path or "").split(".") if path else []:
        if not hasattr(value, "get_fields_and_field_types") or not hasattr(value, part):
            have = (
                ", ".join(value.get_fields_and_field_types())
                if hasattr(value, "get_fields_and_field_types")
                else "none (not a message)"
            )
            raise ValueError(f"--field {path}: no field {part!r} (fields there: {have})")
        value = getattr(value, part)
    return value


def message_to_yaml(message, path: str | None = None) -> str:
    """The text `ros2 topic echo` prints for a message (or its field `path`), without the
    `---` that follows it."""
    value = _plain(message_field(message, path))
    if not isinstance(value, (dict, list)):
        text = yaml.safe_dump(value, default_flow_style=False, width=10**6)
        return text.removesuffix("...\n")
    return yaml.safe_dump(value, default_flow_style=False, sort_keys=False, width=10**6)


def describe_value(kind: int, value) -> str:
    """`ros2 param get`'s line for a parameter value of type `kind` (ParameterType) and its
    Python value (rclpy.parameter.parameter_value_to_python's)."""
    if kind == 0:
        return "Parameter not set."
    return f"{_GET_PREFIX[kind]}: {value}"
