"""What every section of REPLICATION.md shares: the summaries loaded, the verdict rule, number
formats, and the summaries' views (`_Summaries`)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...grid import ROBUSTNESS as ROBUSTNESS_VARIANTS
from ...grid import cell

ALPHA = 0.05


DENSITIES = ("1.2", "200", "400", "600", "800", "998.2")


WATER = "998.2"


class ReportError(ValueError):
    """A summary the report needs is missing or incomplete."""


def load_summaries(docs: Path) -> dict:
    """{"full", "reduced", "pybullet", "torque"} summaries, "full_timing" and "reduced_plan" from
    the
    docs folder ("torque": the sensitivity study of the torque per joint)."""
    docs = Path(docs)
    files = {
        "full": docs / "full" / "summary.json",
        "full_timing": docs / "full" / "timing.json",
        "reduced": docs / "summary.json",
        "torque": docs / "sensitivity-torque" / "summary.json",
        "pybullet": docs / "full-pybullet" / "summary.json",
        "reduced_plan": docs / "experiment.json",
    }
    out = {}
    for key, path in files.items():
        try:
            out[key] = json.loads(path.read_text())
        except FileNotFoundError:
            raise ReportError(
                f"{path} is missing; run `fluidfish analyze` on its experiment first "
                "(see the Makefile's replication targets)"
            ) from None
        except (OSError, json.JSONDecodeError) as exc:
            raise ReportError(f"{path} cannot be read: {exc}") from None
    # Claims 6-8 need every trial's full record and its mid-run elite: the grid's own summary
    # holds them once its trials keep them (all 240 since the grid was run again with them).
    out["text"] = out["full"] if {"6", "7", "8"} <= set(out["full"]["claims"]) else None
    out["rules"] = _optional(docs / "full" / "rules.json")  # RULES.md's verdicts (verdicts.py)
    out["limits"] = _optional(docs / "limits" / "limits.json")  # the sweeps (limits.py)
    out["controls"] = _optional(docs / "controls" / "controls.json")  # (control_runs.py)
    out["sine_grid"] = _csv_rows(docs / "controls" / "sine_grid.csv")  # (controls.py)
    out["optimisers"] = {
        "summary": _optional(docs / "optimisers" / "summary.json"),
        "plan": _optional(docs / "optimisers" / "experiment.json"),
        "timing": _optional(docs / "optimisers" / "timing.json"),
    }
    out["robustness"] = {
        name: {
            "summary": _optional(docs / "robustness" / name / "summary.json"),
            "plan": _optional(docs / "robustness" / name / "experiment.json"),
            "rules": _optional(docs / "robustness" / name / "rules.json"),  # (verdicts.py)
        }
        for name, _ in ROBUSTNESS
    }
    if "run" not in out["full"] or "per_trial" not in next(
        iter(out["full"]["conditions"].values())
    ):
        raise ReportError(
            f"{files['full']} was written by an older `fluidfish analyze`; run it again"
        )
    return out


#: The robustness study's rows (docs/replication/robustness/NAME/), as grid.ROBUSTNESS declares
#: them: name, what the variant changes.
ROBUSTNESS = tuple((v.name, v.label) for v in ROBUSTNESS_VARIANTS)


def _csv_rows(path: Path) -> list[dict] | None:
    """A table's rows as dicts of text, or None while it is not made."""
    import csv

    try:
        with open(path, newline="") as fh:
            return list(csv.DictReader(fh))
    except FileNotFoundError:
        return None


def _optional(path: Path) -> dict | None:
    """A summary that a study still running may not have yet (None then)."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, json.JSONDecodeError) as exc:
        raise ReportError(f"{path} cannot be read: {exc}") from None


def verdict(parts: list[bool]) -> str:
    """ "holds" if every part holds, "partly holds" if some do, "does not hold" otherwise."""
    if parts and all(parts):
        return "holds"
    return "partly holds" if any(parts) else "does not hold"


def _miqr(d: dict, fmt: str = ".3f") -> str:
    return f"{d['median']:{fmt}} [{d['q1']:{fmt}}, {d['q3']:{fmt}}]"


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def _g(x: float) -> str:
    """A p-value as the file prints it: 3 significant digits, e-notation with a real minus."""
    return f"{x:.2g}".replace("e-", "e−").replace("e+", "e")


def _signed(x: float, fmt: str = ".3f") -> str:
    """+0.150 / −0.133 (a real minus sign)."""
    return f"{x:+{fmt}}".replace("-", "−")


def _gait(g: dict) -> str:
    _, f, phase = g["gait"].split(":")
    return f"{g['distance']:.3f} ({float(f):g} Hz, {float(phase):g}°)"


def _engines_table(full: dict, pyb: dict) -> list[dict]:
    """The same seeds on both engines, per condition with trials finished on both: how many,
    each engine's median distance, and the differences per trial (mm)."""
    rows = []
    for name in sorted(full["conditions"], key=_order):
        a, b = pyb["conditions"].get(name), full["conditions"][name]
        if not a or "per_trial" not in a:
            continue
        da = dict(zip(a["per_trial"]["trial"], a["per_trial"]["distance"]))
        db = dict(zip(b["per_trial"]["trial"], b["per_trial"]["distance"]))
        both = sorted(set(da) & set(db))
        if not both:
            continue
        x, y = np.array([da[k] for k in both]), np.array([db[k] for k in both])
        d = np.abs(x - y) * 1000
        rows.append(
            {
                "name": name,
                "n": len(both),
                "pybullet": float(np.median(x)),
                "mujoco": float(np.median(y)),
                "median_mm": float(np.median(d)),
                "largest_mm": float(d.max()),
            }
        )
    return rows


def _order(name: str) -> tuple:
    rho, j = name.split("-")[:2]
    return (int(j[1:]), float(rho[3:]), name)


@dataclass(frozen=True)
class _Summaries:
    """The summaries REPLICATION.md is rendered from, and what more than one part reads of them."""

    s: dict
    full: dict  # the paper's scale (MuJoCo)
    red: dict  # the reduced run (PyBullet)
    pyb: dict  # the paper's scale on PyBullet, partial
    run: dict
    plan: dict
    timing: dict
    fc: dict  # the full grid's conditions
    rc: dict  # the reduced run's conditions
    dens: list  # the densities of the full grid
    rplan: dict  # the reduced run's experiment.json
    air: dict | None
    water: dict
    d32: int  # claim 5's directions in the full grid: 3 vs 2 joints, 2 vs 5 (_direction)
    d25: int

    @classmethod
    def of(cls, s: dict) -> "_Summaries":
        full, red = s["full"], s["reduced"]
        run, fc = full["run"], full["conditions"]
        tests = {(t["a"], t["b"]): t for t in full["claims"]["5"]}
        return cls(
            s,
            full,
            red,
            s["pybullet"],
            run,
            run["plan"],
            s["full_timing"],
            fc,
            red["conditions"],
            [d for d in DENSITIES if cell(d, 2) in fc],
            s["reduced_plan"],
            fc.get(cell(DENSITIES[0], 2)),
            fc[cell(WATER, 2)],
            _direction(tests, 3, 2),
            _direction(tests, 2, 5),
        )


def _tests_text(tests: dict) -> str:
    return "; ".join(
        f"{a} vs {b}: U = {t['U']:.0f}, p = {_g(t['p'])} (Holm {_g(t['p_holm'])}), rank-biserial "
        f"{_signed(t['rank_biserial'], '.2f')}"
        for (a, b), t in tests.items()
    )


def _direction(tests: dict, a: int, b: int) -> int:
    """+1: a significantly (Holm p < ALPHA) farther than b; -1: significantly less far; 0:
    neither."""
    t = tests.get((a, b)) or tests.get((b, a))
    sign = 1 if (t["a"], t["b"]) == (a, b) else -1
    if t["p_holm"] >= ALPHA:
        return 0
    return sign * (1 if t["rank_biserial"] > 0 else -1)


def _label(name: str) -> str:
    rho, j = name.split("-")[:2]
    d = rho[3:]
    if j != "j2":
        return f"{j[1:]} joints"
    return {"1.2": "air", WATER: "water"}.get(d, f"{d} kg/m³")


def _list(items: list[str]) -> str:
    items = list(items)
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def _rise_after(curve: dict, generation: int) -> float:
    """The median curve's relative rise after `generation` (0.05 = 5 % more at the end)."""
    m = curve["median"]
    return m[-1] / m[min(generation, len(m)) - 1] - 1


def _share_by(curve: dict, generation: int) -> float:
    """The share of the median curve's whole rise reached by `generation`."""
    m = curve["median"]
    whole = m[-1] - m[0]
    return (m[min(generation, len(m)) - 1] - m[0]) / whole if whole > 0 else 1.0


def _parts_text(parts: list[tuple[str, bool]]) -> str:
    return "; ".join(f"{name}: {'holds' if ok else 'does not hold'}" for name, ok in parts)


def _complete(summary: dict | None) -> bool:
    """A robustness variant's summary with every planned trial finished (None: not run yet)."""
    return (
        summary is not None
        and summary["run"]["trials_finished"] >= summary["run"]["trials_planned"]
    )
