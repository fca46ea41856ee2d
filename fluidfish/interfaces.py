"""ROS interface types by their names: one lookup for every module that turns a type's name
(`msgs_spec/msg/GenerationStats`, as bags and the graph name it) into its Python class."""

from __future__ import annotations

import importlib

__all__ = ["message_class"]


def message_class(type_name: str):
    """The Python class of a ROS type named like `msgs_spec/msg/GenerationStats`; ValueError in
    one line when no such type is installed."""
    try:
        pkg, kind, name = type_name.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise ValueError(f"the message type {type_name!r} is not installed here") from None
