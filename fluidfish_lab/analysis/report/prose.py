"""The report's prose as Jinja2 templates (`templates/*.md.j2`) over the records the report's
sections compute: the code decides what the numbers are and what they say, the template how
it is written. One environment for every section: strict (a field the template names and the
record lacks is an error, not an empty string), blocks trimmed, and a `fmt` filter for Python
format specs (`{{ x | fmt(".3f") }}`)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

__all__ = ["render"]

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
    env.filters["fmt"] = format
    return env


def render(name: str, **records) -> str:
    """Template `name` (in templates/) filled from `records`, without trailing newlines (the
    report's template places each block)."""
    return _environment().get_template(name).render(**records).rstrip("\n")
