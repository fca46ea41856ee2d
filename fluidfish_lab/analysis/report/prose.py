"""The report's prose as Jinja2 templates (`templates/*.md.j2`) over the records the report's
sections compute: the code decides what the numbers are and what they say, the template how
it is written. One environment for every section: strict (a field the template names and the
record lacks is an error, not an empty string), blocks trimmed, and a `fmt` filter for Python
format specs (`{{ x | fmt(".3f") }}`)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

__all__ = ["render", "macro", "sig2"]

FOLDER = Path(__file__).resolve().parent / "templates"


@cache
def _environment():
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(FOLDER),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=False,
        autoescape=False,
    )
    from .common import _g, _gait, _list, _miqr, _pct, _signed

    env.filters["fmt"] = format
    env.filters["sig2"] = sig2
    env.filters["miqr"] = _miqr  # median [q1, q3] of a `describe` record
    env.filters["pct"] = _pct  # a share as "42 %"
    env.filters["g"] = _g  # a p-value, with a real minus in its exponent
    env.filters["signed"] = _signed  # +0.15 / −0.13
    env.filters["minus"] = lambda text: text.replace("-", "−", 1) if text[:1] == "-" else text
    env.filters["gait"] = _gait  # a sine gait's distance (Hz, degrees)
    env.filters["listed"] = _list  # "a, b and c"
    env.filters["kgm3"] = lambda d: f"{d} kg/m³"
    env.filters["exception"] = lambda e: f"{e[0]} at {e[1]} kg/m³ ({e[2]:.2f})"
    env.filters["per_joint"] = lambda n, budget: f"{budget / n:.4g}"  # a budget shared
    return env


def sig2(x: float) -> str:
    """x to two significant digits, as a reader writes it: 0.0039, 3.9, 120, 3900; 4.6e-06
    below 1e-3."""
    text = f"{x:.2g}"
    return f"{float(text):.0f}" if "e+" in text else text


def macro(name: str, which: str, *args) -> str:
    """Macro `which` of template `name` called on `args` (a template of several fields), without
    trailing newlines."""
    return str(getattr(_environment().get_template(name).module, which)(*args)).rstrip("\n")


def render(name: str, **records) -> str:
    """Template `name` (in templates/) filled from `records`, without trailing newlines (the
    report's template places each block)."""
    return _environment().get_template(name).render(**records).rstrip("\n")
