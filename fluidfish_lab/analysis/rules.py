"""The tests of docs/replication/RULES.md (section 5), pure: numbers in, verdicts out.

A part judged on one condition is a sign test with ties (within the margin) counted against
the claim; a comparison of two conditions is Mann-Whitney U; a trend over the densities is
Spearman's rank correlation. Holm's correction runs over all the tests of one claim. Each test
returns a `Test`, whose `holds(p_holm)` and `contradicted(p_holm)` apply the section's rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .replication import holm

__all__ = ["ALPHA", "Test", "sign_test", "trend", "holm", "judge", "verdict", "VERDICTS"]

ALPHA = 0.05
#: A claim's verdicts, from best to worst (section 5).
VERDICTS = ("holds", "partly holds", "does not hold", "contradicted")


@dataclass(frozen=True)
class Test:
    """One test of a claim's part: its statistic, its p-values for the claimed direction and
    for the other, and whether the effect is beyond the margin either way."""

    what: str
    n: int
    effect: float  # the median metric beyond the null (or the trend's effect), claimed sign +
    p: float  # one-sided, for the claimed direction
    p_other: float  # one-sided, for the other direction
    beyond: bool  # the effect beyond the margin in the claimed direction
    beyond_other: bool  # ... in the other direction
    detail: str = ""

    def holds(self, p_holm: float) -> bool:
        return self.beyond and p_holm < ALPHA

    def contradicted(self, p_holm_other: float) -> bool:
        return self.beyond_other and p_holm_other < ALPHA


def _binom_tail(k: int, n: int) -> float:
    """P(X >= k) for X ~ Binomial(n, 1/2)."""
    return float(sum(math.comb(n, i) for i in range(k, n + 1)) / 2**n) if n else 1.0


def sign_test(what: str, values, null: float, margin: float, sign: int = +1) -> Test:
    """The part holds in the trials of `values` when the metric is beyond null + margin in the
    claimed direction (`sign` +1: above, -1: below) in enough trials: successes are trials beyond
    the margin in that direction, everything else (ties within the margin, NaN) counts against."""
    x = np.asarray([v for v in values], dtype=float)
    n = x.size
    d = sign * (x - null)
    ok = int(np.sum(d > margin))
    other = int(np.sum(d < -margin))
    med = float(np.nanmedian(d)) if n and np.isfinite(d).any() else float("nan")
    return Test(
        what,
        n,
        med,
        _binom_tail(ok, n),
        _binom_tail(other, n),
        bool(med > margin),
        bool(med < -margin),
        f"{ok} of {n} beyond the margin, {other} the other way",
    )


def trend(what: str, x, y, margin: float, sign: int, effect: float) -> Test:
    """Spearman's rank correlation of y against x (two-sided p), the claimed direction `sign`
    (-1: y falls as x rises); `effect`, signed so that the claim's direction is positive (for
    "falls with density": the lowest density's median minus the highest's), must exceed
    `margin`."""
    from scipy import stats

    res = stats.spearmanr(x, y)
    rho = float(res.statistic)
    p2 = float(res.pvalue)
    toward = sign * rho > 0
    return Test(
        what,
        len(x),
        effect,
        p2 if toward else 1.0,
        p2 if not toward else 1.0,
        bool(effect > margin),
        bool(effect < -margin),
        f"Spearman rho = {rho:.3f}",
    )


def judge(tests: list[Test]) -> list[str]:
    """Each test's outcome under Holm over all of them: "holds", "contradicted" or "none"."""
    ph = holm([t.p for t in tests])
    po = holm([t.p_other for t in tests])
    out = []
    for t, a, b in zip(tests, ph, po):
        out.append("holds" if t.holds(a) else "contradicted" if t.contradicted(b) else "none")
    return out


def verdict(outcomes: list[str]) -> str:
    """A claim's verdict from its parts' outcomes (section 5)."""
    if outcomes and all(o == "holds" for o in outcomes):
        return "holds"
    if any(o == "holds" for o in outcomes):
        return "partly holds"
    if any(o == "contradicted" for o in outcomes):
        return "contradicted"
    return "does not hold"
