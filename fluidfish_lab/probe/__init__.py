"""Inspecting a running system from the project's own CLI, for a user without a ROS desktop:
`fluidfish node|topic|param ...` mirror the `ros2` verbs and their output (`probe.node`, the
one module here that speaks ROS), `fluidfish bag info` mirrors `ros2 bag info` (`probe.baginfo`).

This module holds what needs no ROS: messages as the YAML `ros2 topic echo` prints, parameter
values as `ros2 param get` prints them and as `ros2 param set` parses them.
"""

from __future__ import annotations

import array
import math

import yaml

from fluidfish.interfaces import message_class

__all__ = [
    "message_to_yaml",
    "message_field",
    "parameter_value_of",
    "describe_value",
    "value_of",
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
_FIELDS = {
    1: "bool_value",
    2: "integer_value",
    3: "double_value",
    4: "string_value",
    5: "byte_array_value",
    6: "bool_array_value",
    7: "integer_array_value",
    8: "double_array_value",
    9: "string_array_value",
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


def value_of(pv):
    """The Python value of an rcl_interfaces/msg/ParameterValue (None when not set)."""
    field = _FIELDS.get(pv.type)
    if field is None:
        return None
    value = getattr(pv, field)
    return list(value) if pv.type >= 5 else value


def describe_value(pv) -> str:
    """`ros2 param get`'s line for a parameter value."""
    if pv.type == 0:
        return "Parameter not set."
    value = value_of(pv)
    return f"{_GET_PREFIX[pv.type]}: {value}"


def parameter_value_of(text: str):
    """An rcl_interfaces/msg/ParameterValue of a command-line value, read as YAML as `ros2
    param set` does (`1.2` a double, `30` an integer, `true` a boolean, `[/w0, /w1]` a string
    array, anything else a string); ValueError for a mixed list."""
    from rcl_interfaces.msg import ParameterType, ParameterValue

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    pv = ParameterValue()
    kinds = (
        (bool, ParameterType.PARAMETER_BOOL, ParameterType.PARAMETER_BOOL_ARRAY),
        (int, ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_INTEGER_ARRAY),
        (float, ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY),
        (str, ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_STRING_ARRAY),
    )
    if isinstance(value, list):
        for cls, _, array in kinds:
            if value and all(type(v) is cls for v in value):
                pv.type = array
                setattr(pv, _FIELDS[array], value)
                return pv
        if value and all(isinstance(v, (int, float)) and type(v) is not bool for v in value):
            pv.type = ParameterType.PARAMETER_DOUBLE_ARRAY
            pv.double_array_value = [float(v) for v in value]
            return pv
        if not value:
            pv.type = ParameterType.PARAMETER_STRING_ARRAY
            return pv
        raise ValueError(f"{text!r}: a list's values must all be of one type")
    for cls, single, _ in kinds:
        if type(value) is cls:
            pv.type = single
            setattr(pv, _FIELDS[single], value)
            return pv
    pv.type = ParameterType.PARAMETER_STRING
    pv.string_value = text
    return pv
