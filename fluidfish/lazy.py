"""Package attributes imported on first use (PEP 562), so that importing a package (for its
console-script launcher, `<package>/entry.py`) runs nothing heavy before the launcher can hold
Ctrl-C and SIGTERM (fluidfish.lifecycle)."""

from __future__ import annotations

import importlib

__all__ = ["lazy_exports"]


def lazy_exports(package: str, where: dict[str, str]):
    """`__getattr__` and `__dir__` for package `package` whose public name N lives in its
    submodule `where[N]` (relative, e.g. ".config")."""

    def __getattr__(name: str):
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(where[name], package), name)
        globals_of_package = importlib.import_module(package).__dict__
        globals_of_package[name] = value  # later lookups skip this function
        return value

    def __dir__():
        return sorted(set(where) | set(importlib.import_module(package).__dict__))

    return __getattr__, __dir__
