"""An experiment's summary.md and summary.json (`write_summary`): the statistics per claim of
analysis/replication.py, the run's facts (trials, episodes, engine) and its timing, in words."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fluidfish.files import atomic_write

from ..grid import cell
from .paper_figures import joint_name
from .replication import describe, experiment_suffix, grid_name, summarize

__all__ = ["write_summary", "run_timing"]

#: Two finished trials further apart than this, and than STOPPED_GAP_FACTOR times the median gap,
#: mean the run was stopped (or paused) in between; the gap is not counted as running time.
STOPPED_GAP_S = 10 * 60
STOPPED_GAP_FACTOR = 5


def _trial_timing(trial: Path) -> dict | None:
    """A finished trial's wall time: its timing.json (experiment.trial), or the wall_s that
    result.json held before timing.json existed."""
    for path, keys in ((trial / "timing.json", None), (trial / "result.json", ("wall_s",))):
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if keys is None or "wall_s" in data:
            return {"wall_s": data["wall_s"], "resumed": data.get("resumed", False)}
    return None


def run_timing(out: Path) -> dict:
    """The experiment's running time, from the finishing times of its trials' result.json files:
    the span from the first to the last, less any gap longer than STOPPED_GAP_S and
    STOPPED_GAP_FACTOR times the median gap (the run was stopped and resumed). The first trial's
    own duration is not in the span (nothing records when it started). Kept out of summary.json,
    whose numbers a rerun reproduces bit for bit; these depend on the machine and the day."""
    from dataclasses import fields

    from ..grid import TrialSpec

    steps_per_episode = next(f.default for f in fields(TrialSpec) if f.name == "steps")
    paths = sorted(Path(out).glob("*/trial-*/result.json"), key=lambda p: p.stat().st_mtime)
    finished = np.array([p.stat().st_mtime for p in paths])
    gaps = np.diff(finished) if len(finished) > 1 else np.zeros(0)
    stopped = (
        gaps > max(STOPPED_GAP_S, STOPPED_GAP_FACTOR * float(np.median(gaps)))
        if gaps.size
        else gaps > 0
    )
    running = float(gaps[~stopped].sum())
    steps = 0
    for p in paths[1:]:  # the first trial's time is not in the span
        r = json.loads(p.read_text())
        steps += r["generations"] * r["population"] * steps_per_episode
    walls: dict[str, list[float]] = {}
    for p in paths:
        t = _trial_timing(p.parent)
        if t is not None and not t.get("resumed"):
            walls.setdefault(grid_name(p.parent.parent.name, experiment_suffix(out)), []).append(
                t["wall_s"]
            )
    return {
        "trials": len(paths),
        "wall_s_per_condition": {name: describe(w) for name, w in sorted(walls.items())},
        "running_s": running,
        "stops": int(stopped.sum()),
        "trials_per_hour": (len(paths) - 1) / running * 3600 if running > 0 else None,
        "fish_steps_per_s": steps / running if running > 0 else None,
    }


def _fmt(d: dict, scale: float = 1.0, unit: str = "") -> str:
    if not d or d.get("n", 0) == 0:
        return "–"
    return (
        f"{d['median'] * scale:.3g}{unit} [{d['q1'] * scale:.3g}, {d['q3'] * scale:.3g}], "
        f"mean {d['mean'] * scale:.3g} ± {d['sd'] * scale:.3g} (n={d['n']})"
    )


def write_summary(out: Path, trials: int | None = None, dest: Path | None = None) -> dict:
    """summarize(out, trials) into DEST/summary.json and DEST/summary.md, run_timing(out) into
    DEST/timing.json (DEST: the experiment folder unless given); returns the summary."""
    s = summarize(out, trials)
    dest = Path(out if dest is None else dest)
    dest.mkdir(parents=True, exist_ok=True)
    atomic_write(Path(dest, "summary.json"), json.dumps(s, indent=1, sort_keys=True) + "\n")
    timing = run_timing(out)
    atomic_write(Path(dest, "timing.json"), json.dumps(timing, indent=1, sort_keys=True) + "\n")
    lines = _condition_table(s["conditions"])
    lines += _claims_1_to_5_lines(s["claims"])
    lines += _claims_6_to_8_lines(s["claims"])
    lines += _optimiser_lines(s.get("optimisers"), timing)
    lines += _body_lines(s.get("bodies"))
    atomic_write(Path(dest, "summary.md"), "\n".join(lines) + "\n")
    return s


def _condition_table(conditions: dict) -> list[str]:
    """summary.md's table: a row per condition."""
    lines = [
        "# Experiment summary",
        "",
        "Per condition: median [quartiles], mean ± SD over the finished trials.",
        "",
        "| condition | trials | best distance [m] | best fitness | lag front→tail [s] | "
        "tail/front amplitude |"
        " unbend/bend speed per joint | best sine gait [m] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, c in sorted(conditions.items()):
        gait = c.get("best_sine_gait")
        gait_cell = f"{gait['distance']:.3f} ({gait['gait']})" if gait else "–"
        unbend = "; ".join(_fmt(u) for u in c["unbend_over_bend"])
        lines.append(
            f"| {name} | {c['trials']} | {_fmt(c['distance'])} | {_fmt(c['fitness'])} | "
            f"{_fmt(c['lag_s'])} | "
            f"{_fmt(c['amplitude_ratio'])} | {unbend} | {gait_cell} |"
        )
    return lines


def _claims_1_to_5_lines(cl: dict) -> list[str]:
    """summary.md's claims 1-5, a line each (those the experiment measures)."""
    lines = ["", "## Claims", ""]
    if "1" in cl:
        lines.append(
            f"1. Spearman ρ(density, distance) = {cl['1']['spearman_rho']:.3f}, p = "
            f"{cl['1']['p']:.3g} "
            f"(n = {cl['1']['n']}); the paper: negative."
        )
    if "2" in cl:
        lines.append(
            f"2. lag front→tail {_fmt(cl['2']['lag_s'])} s, front-to-back in "
            f"{cl['2']['share_front_to_back']:.0%} of trials; tail/front amplitude "
            f"{_fmt(cl['2']['amplitude_ratio'])}, tail larger in "
            f"{cl['2']['share_tail_larger']:.0%}."
        )
    if "3" in cl:
        lines.append(
            "3. ω_unbend/ω_bend per joint: "
            + "; ".join(
                f"{joint_name(j, len(cl['3']['unbend_over_bend']))}: {_fmt(d)}, > 1 in {sh:.0%}"
                for j, (d, sh) in enumerate(
                    zip(cl["3"]["unbend_over_bend"], cl["3"]["share_unbend_faster"])
                )
            )
            + "."
        )
    if "4" in cl:
        lines.append(
            "4. median best-so-far fitness, first → last generation: "
            + "; ".join(
                f"{k}: {v['first']:.3g} → {v['last']:.3g} (rises in {v['share_rising']:.0%})"
                for k, v in sorted(cl["4"].items())
            )
            + "."
        )
    if "5" in cl:
        lines.append(
            "5. water, Mann–Whitney (two-sided, Holm-corrected): "
            + "; ".join(
                f"{t['a']} vs {t['b']} joints: medians {t['median_a']:.3f} / {t['median_b']:.3f} "
                f"m, U = {t['U']:.0f}, "
                f"p = {t['p']:.3g} (Holm {t['p_holm']:.3g}), rank-biserial "
                f"{t['rank_biserial']:+.2f}"
                for t in cl["5"]
            )
            + "."
        )
    return lines


def _body_lines(bodies: dict | None) -> list[str]:
    """summary.md's table of the URDF bodies against the built-in fish (the bodies
    experiment)."""
    if not bodies:
        return []
    lines = [
        "",
        "## Bodies",
        "",
        f"The built-in 2-joint fish in water: {_fmt(bodies['built_in'])} m."
        if bodies["built_in"]
        else "The built-in fish has no finished trial in water yet.",
        "",
        "| body | joints | fluid [kg/m³] | trials | final distance [m] | vs the built-in fish: "
        "Mann–Whitney U, p (Holm), rank-biserial (+ = farther) |",
        "|---|---|---|---|---|---|",
    ]
    for r in bodies["rows"]:
        test = (
            f"U = {r['U']:.0f}, p = {r['p']:.3g} ({r['p_holm']:.3g}), {r['rank_biserial']:+.2f}"
            if "p" in r
            else "–"
        )
        lines.append(
            f"| {r['body']} | {r['joints']} | {r['fluid_density']:g} | {r['trials']} | "
            f"{_fmt(r['distance'])} | {test} |"
        )
    return lines


def _optimiser_lines(rows: dict | None, timing: dict) -> list[str]:
    """summary.md's table of the optimisers experiment (the wall times: timing.json's)."""
    if not rows:
        return []
    lines = [
        "",
        "## Optimisers (water, 2 joints)",
        "",
        "| optimiser | trials | episodes | final distance [m] | best fitness | vs RCGA: "
        "Mann–Whitney p (Holm), rank-biserial | wall time per trial [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    from fluid_sim_node.config import WATER_DENSITY

    base = cell(WATER_DENSITY)
    for a, r in rows.items():
        test = f"{r['p']:.3g} ({r['p_holm']:.3g}), {r['rank_biserial']:+.2f}" if "p" in r else "–"
        w = timing.get("wall_s_per_condition", {}).get(base if a == "rcga" else f"{base}-{a}")
        wall = f"{w['median']:.0f}" if w and w["n"] else "–"
        lines.append(
            f"| {r['label']} | {r['trials']} | {r['episodes']} | {_fmt(r['distance'])} | "
            f"{_fmt(r['fitness'])} | {test} | {wall} |"
        )
    return lines


def _claims_6_to_8_lines(cl: dict) -> list[str]:
    """summary.md's lines for the claims the paper's text makes beyond the five."""
    lines = []
    if "6" in cl:
        lines.append(
            f"6. Spearman ρ(density, front joint's frequency) = {cl['6']['spearman_rho']:.3f}, "
            f"p = {cl['6']['p']:.3g} (n = {cl['6']['n']}); the paper: negative (lower density, "
            "faster)."
        )
    for fluid, e in sorted(cl.get("7", {}).items()):
        parts = []
        for key, unit in (("distance", "m"), ("frequency_hz", "Hz")):
            t = e.get(key)
            if not t:
                continue
            test = f", Wilcoxon p = {t['p']:.3g} over {t['n_changed']} changed" if "p" in t else ""
            parts.append(
                f"{key} mid {_fmt(t['mid'])} vs final {_fmt(t['final'])} {unit}, mid less in "
                f"{t['share_mid_less']:.0%}, greater in {t['share_mid_greater']:.0%}, the same "
                f"elite in {t['share_equal']:.0%}{test}"
            )
        lines.append(
            f"7. rho {fluid}, the generation-{e['generation']} elite against the final one "
            f"({e['n']} trials): " + "; ".join(parts) + "."
        )
    if "8" in cl:
        t = cl["8"]["tests"]
        lines.append(
            "8. 3 vs 5 joints, Mann–Whitney (Holm over two): "
            + "; ".join(
                f"{k}: medians {v['median_3']:.3g} / {v['median_5']:.3g}, p = {v['p']:.3g} "
                f"(Holm {v['p_holm']:.3g}), rank-biserial {v['rank_biserial']:+.2f}"
                for k, v in t.items()
            )
            + "."
        )
    return lines
