"""REPLICATION.md, rendered from the experiments' summaries (`fluidfish report`).

The prose is a template (docs/replication/REPLICATION.template.md) whose `{name}` fields are
filled from three summary.json files that `fluidfish analyze` writes: the paper's scale
(docs/replication/full/), the reduced run with the baselines (docs/replication/), and the
paper's scale on PyBullet, partial (docs/replication/full-pybullet/). Every number and every
verdict in the file comes from them, by the rules below, so the file cannot drift from the data:
a test renders it again and compares.

Verdicts (stated in the file too): a part of a claim holds when the pooled median is on the
claimed side and more than half of the trials are; a comparison holds when its Holm-corrected
Mann-Whitney p is below ALPHA in the claimed direction, and is "reversed" when it is below ALPHA
in the other. A claim holds when all its parts do, partly when some do, and does not otherwise.
Nothing here runs physics or statistics: those are in analysis/replication.py.
"""

from __future__ import annotations

from pathlib import Path

from .claims import (
    _claim_1,
    _claim_2,
    _claim_3,
    _claim_4,
    _claim_5,
    _the_engines,
    _the_run,
    _torque_study,
)
from .common import ALPHA, ReportError, _Summaries, load_summaries, verdict
from .judged import _by_the_rules, _controls, _limits, _paper_beside
from .studies import (
    ROBUST_LIMITS,  # noqa: F401
    _baselines,
    _optimisers,
    _robustness,
)
from .text_claims import _claim_6, _claim_7, _claim_8

__all__ = ["ALPHA", "load_summaries", "values", "render", "verdict", "ReportError"]


def values(s: dict) -> dict:
    """Every `{field}` of the template, from the summaries: claim by claim, each part of the
    file filled by a function of its own over the same summaries (`_Summaries`)."""
    x = _Summaries.of(s)
    v: dict = {}
    for part in (
        _the_run,
        _the_engines,
        _claim_1,
        _claim_2,
        _claim_3,
        _claim_4,
        _claim_5,
        _torque_study,
        _baselines,
        _claim_6,
        _claim_7,
        _claim_8,
        _robustness,
        _optimisers,
    ):
        part(x, v)
    _by_the_rules(s.get("rules"), v)
    _limits(s.get("limits"), v)
    _controls(s.get("controls"), s.get("sine_grid"), v)
    _paper_beside(x, s.get("rules"), v)
    return v


def render(docs: Path, template: Path) -> str:
    """The text of REPLICATION.md from the summaries in `docs` and the `template`."""
    try:
        text = Path(template).read_text()
    except OSError as exc:
        raise ReportError(f"cannot read the template {template}: {exc.strerror}") from None
    v = values(load_summaries(docs))
    try:
        return text.format_map(v)
    except (KeyError, IndexError, ValueError) as exc:
        raise ReportError(f"{template}: field {exc} is not one the report fills") from None
