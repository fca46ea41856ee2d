"""Statistics of an experiment folder, claim by claim (docs/replication/RULES.md section 1
quotes the claims), with scipy.

Reads every finished trial's result.json (and each condition's gaits.json, the sine-gait
baseline) and returns plain numbers; `write_summary` also writes them as summary.json and
summary.md. Nothing here runs physics.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..grid import cell

__all__ = [
    "load_results",
    "experiment_suffix",
    "grid_name",
    "describe",
    "summarize",
    "holm",
    "run_facts",
]


def load_results(out: Path, trials: int | None = None) -> dict[str, list[dict]]:
    """{condition name: [trial results, by trial index]} of the finished trials in `out` (of
    trials 0 ... trials - 1 only, if given: a comparison at equal scale). The names are the
    grid's (rho998.2-j5): an experiment-wide setting that names its folders too (the torque
    budget's "-tau0.02") is left out, as every condition has it (experiment.json says it)."""
    by: dict[str, list[dict]] = {}
    suffix = experiment_suffix(out)
    for path in sorted(Path(out).glob("*/trial-*/result.json")):
        r = json.loads(path.read_text())
        if trials is not None and r["trial"] >= trials:
            continue
        r.pop("wall_s", None), r.pop("resumed", None)  # timing, in results of 2026-12-18 only
        r["_folder"] = str(path.parent)
        mid = path.parent / "midrun.json"  # experiment.midrun's, when recorded
        r["_mid_run"] = json.loads(mid.read_text()) if mid.exists() else None
        by.setdefault(grid_name(r["name"], suffix), []).append(r)
    for rs in by.values():
        rs.sort(key=lambda r: r["trial"])
    return by


def experiment_suffix(out: Path) -> str:
    """What the experiment's own drag model and physics variants add to every condition's
    folder name ("-mujoco-box" for MuJoCo's box model, "-tau0.02" for a torque budget of
    0.02 N m), from experiment.json; "" for none. (A baseline of another drag model keeps its
    own: its name does not end so.)"""
    from ..grid import VARIANTS

    meta = Path(out) / "experiment.json"
    saved = json.loads(meta.read_text()) if meta.exists() else {}
    drag = saved.get("drag_model", "pressure")
    return ("" if drag == "pressure" else f"-{drag}") + "".join(
        f"-{v.suffix}{saved[v.name]:g}" for v in VARIANTS if saved.get(v.name) is not None
    )


def grid_name(name: str, suffix: str) -> str:
    """A condition's folder name without the experiment-wide `suffix`."""
    return name[: -len(suffix)] if suffix and name.endswith(suffix) else name


def describe(values) -> dict:
    """n, median, quartiles, mean and sample SD of `values` (NaNs left out)."""
    x = np.asarray([v for v in values if v is not None and not math.isnan(v)], dtype=float)
    if x.size == 0:
        return {"n": 0}
    q1, med, q3 = np.percentile(x, [25, 50, 75])
    return {
        "n": int(x.size),
        "median": float(med),
        "q1": float(q1),
        "q3": float(q3),
        "mean": float(x.mean()),
        "sd": float(x.std(ddof=1)) if x.size > 1 else 0.0,
    }


def holm(pvalues: list[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values, in the input order."""
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    adjusted, running = [0.0] * m, 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        adjusted[i] = running
    return adjusted


#: What summary.json keeps of every trial (result.json's names), for statistics over trials
#: that the report makes (claims 6-8, the robustness table).
PER_TRIAL = (
    "distance",
    "fitness",
    "frequency_hz",
    "amplitude_deg",
    "lag_s",
    "amplitude_ratio",
    "unbend_over_bend",
)


def _best_distance_curve(result: dict) -> list[float]:
    """The best individual's distance from the start in every generation (generations.csv)."""
    import csv

    with open(Path(result["_folder"]) / "generations.csv", newline="") as fh:
        return [float(row["best_distance"]) for row in csv.DictReader(fh)]


def _against_density(results: dict, pick) -> dict | None:
    """Spearman's rank correlation of pick(trial) against the fluid's density over every
    2-joint trial of Table 3's fluids (None with fewer than two fluids)."""
    from scipy import stats

    from fluid_sim_node.config import PAPER_DENSITIES

    rho, x = [], []
    for d in PAPER_DENSITIES:
        for r in _cond(results, d, 2):
            rho.append(d)
            x.append(pick(r))
    if len(set(rho)) < 2:
        return None
    res = stats.spearmanr(rho, x)
    return {"spearman_rho": float(res.statistic), "p": float(res.pvalue), "n": len(rho)}


def _cond(results: dict, rho: float, joints: int, suffix: str = "") -> list[dict]:
    return results.get(cell(rho, joints) + suffix, [])


def summarize(out: Path, trials: int | None = None) -> dict:
    """Every number REPLICATION.md reports, from the trials finished so far (of the first
    `trials` of each condition, if given)."""
    from fluid_sim_node.config import WATER_DENSITY

    results = load_results(out, trials)
    summary: dict = {"conditions": {}, "claims": {}}
    for name, rs in results.items():
        summary["conditions"][name] = _condition_entry(out, rs)
    # Claim 1: the lower the density, the farther (Spearman over every trial of Table 3).
    c1 = _against_density(results, lambda r: r["distance"])
    if c1:
        summary["claims"]["1"] = c1
    _claims_2_3(results, summary)
    _claim_4(results, summary)
    _claim_5(results, summary)
    _claims_6_to_8(results, summary)
    _optimisers(results, summary)
    _bodies(results, summary)
    summary["water_2_joint_trials"] = len(_cond(results, WATER_DENSITY, 2))
    summary["run"] = run_facts(out, results, trials)
    return summary


def _condition_entry(out: Path, rs: list) -> dict:
    """One condition's statistics over its trials (and its mid-run elites, its sine gait)."""
    entry = {
        "trials": len(rs),
        "distance": describe([r["distance"] for r in rs]),
        "fitness": describe([r["best_fitness"] for r in rs]),
        "lag_s": describe([r["lag_s"] for r in rs]),
        "amplitude_ratio": describe([r["amplitude_ratio"] for r in rs]),
        "unbend_over_bend": [
            describe([r["unbend_over_bend"][j] for r in rs])
            for j in range(len(rs[0]["unbend_over_bend"]))
        ],
        "frequency_hz": [
            describe([r["frequency_hz"][j] for r in rs]) for j in range(len(rs[0]["frequency_hz"]))
        ],
        "amplitude_deg": [
            describe([r["amplitude_deg"][j] for r in rs])
            for j in range(len(rs[0]["amplitude_deg"]))
        ],
        "per_trial": {
            "trial": [r["trial"] for r in rs],
            **{key: [r[key] for r in rs] for key in PER_TRIAL},
        },
    }
    mids = [r["_mid_run"] for r in rs]
    if any(m is not None for m in mids):
        entry["mid_run"] = {
            "generation": next(m["generation"] for m in mids if m is not None),
            "trial": [r["trial"] for r, m in zip(rs, mids) if m is not None],
            **{
                key: [m[key] for m in mids if m is not None]
                for key in ("distance", "fitness", "frequency_hz", "amplitude_deg")
            },
        }
    gaits = Path(out) / rs[0]["name"] / "gaits.json"
    if gaits.exists():
        entry["best_sine_gait"] = json.loads(gaits.read_text())
    return entry


def _claims_2_3(results: dict, summary: dict) -> None:
    """Claims 2-3: front-to-back lag > 0, tail amplitude > front, unbend faster than bend."""
    from fluid_sim_node.config import PAPER_DENSITIES

    pooled = [r for d in PAPER_DENSITIES for r in _cond(results, d, 2)]
    if pooled:
        summary["claims"]["2"] = {
            "lag_s": describe([r["lag_s"] for r in pooled]),
            "share_front_to_back": float(np.mean([r["lag_s"] > 0 for r in pooled])),
            "amplitude_ratio": describe([r["amplitude_ratio"] for r in pooled]),
            "share_tail_larger": float(np.mean([r["amplitude_ratio"] > 1 for r in pooled])),
        }
        n = len(pooled[0]["unbend_over_bend"])
        summary["claims"]["3"] = {
            "unbend_over_bend": [
                describe([r["unbend_over_bend"][j] for r in pooled]) for j in range(n)
            ],
            "share_unbend_faster": [
                float(np.mean([r["unbend_over_bend"][j] > 1 for r in pooled])) for j in range(n)
            ],
        }


def _claim_4(results: dict, summary: dict) -> None:
    """Claim 4: best-so-far rises: median curve and IQR band per condition; first vs last."""
    curves = {}
    for name, rs in results.items():
        c = np.array([r["best_so_far"] for r in rs])
        q1, med, q3 = np.percentile(c, [25, 50, 75], axis=0)
        curves[name] = {
            "median": med.tolist(),
            "q1": q1.tolist(),
            "q3": q3.tolist(),
            "evaluations": rs[0]["evaluations"],
            "share_rising": float(np.mean(c[:, -1] > c[:, 0])),
        }
        d = np.array([_best_distance_curve(r) for r in rs])
        q1, med, q3 = np.percentile(d, [25, 50, 75], axis=0)
        curves[name]["best_distance"] = {
            "median": med.tolist(),
            "q1": q1.tolist(),
            "q3": q3.tolist(),
        }
    summary["curves"] = curves
    if curves:
        summary["claims"]["4"] = {
            name: {
                "first": v["median"][0],
                "last": v["median"][-1],
                "share_rising": v["share_rising"],
            }
            for name, v in curves.items()
        }


def _claim_5(results: dict, summary: dict) -> None:
    """Claim 5: in water, 3 joints farther than 2, 5 less far than 2 (Mann-Whitney, Holm)."""
    from scipy import stats

    from fluid_sim_node.config import WATER_DENSITY

    topo = {n: [r["distance"] for r in _cond(results, WATER_DENSITY, n)] for n in (2, 3, 5)}
    pairs = [
        (a, b) for a, b in ((3, 2), (2, 5), (3, 5)) if len(topo[a]) >= 2 and len(topo[b]) >= 2
    ]
    if pairs:
        tests = []
        for a, b in pairs:
            res = stats.mannwhitneyu(topo[a], topo[b], alternative="two-sided")
            effect = (
                2 * res.statistic / (len(topo[a]) * len(topo[b])) - 1
            )  # rank-biserial, + = a farther
            tests.append(
                {
                    "a": a,
                    "b": b,
                    "U": float(res.statistic),
                    "p": float(res.pvalue),
                    "rank_biserial": float(effect),
                    "median_a": float(np.median(topo[a])),
                    "median_b": float(np.median(topo[b])),
                }
            )
        for t, p in zip(tests, holm([t["p"] for t in tests])):
            t["p_holm"] = p
        summary["claims"]["5"] = tests


def _against(sample: list, reference: list) -> dict:
    """A two-sided Mann-Whitney test of `sample` against `reference`: U, p and the rank-biserial
    correlation (+ = the sample larger)."""
    from scipy import stats

    res = stats.mannwhitneyu(sample, reference, alternative="two-sided")
    return {
        "U": float(res.statistic),
        "p": float(res.pvalue),
        "rank_biserial": float(2 * res.statistic / (len(sample) * len(reference)) - 1),
    }


def _bodies(results: dict, summary: dict) -> None:
    """The bodies experiment: every URDF body's final distance in water against the built-in
    2-joint fish's, a two-sided Mann-Whitney test, Holm-corrected over the bodies; only when a
    condition has a body of its own."""

    from fluid_sim_node.config import WATER_DENSITY

    from ..grid import body_name

    bodies = {name: rs for name, rs in results.items() if rs and rs[0]["condition"].get("body")}
    if not bodies:
        return
    base = [r["distance"] for r in _cond(results, WATER_DENSITY, 2)]
    rows = []
    for name, rs in bodies.items():
        d = [r["distance"] for r in rs]
        row = {
            "condition": name,
            "body": body_name(rs[0]["condition"]["body"]),
            "joints": rs[0]["condition"]["joints"],
            "fluid_density": rs[0]["condition"]["fluid_density"],
            "trials": len(rs),
            "distance": describe(d),
        }
        if len(d) >= 2 and len(base) >= 2:
            row |= _against(d, base)
        rows.append(row)
    tested = [r for r in rows if "p" in r]
    for r, p in zip(tested, holm([r["p"] for r in tested])):
        r["p_holm"] = p
    summary["bodies"] = {"built_in": describe(base) if base else None, "rows": rows}


#: The optimisers experiment's labels, by algorithm (grid.OPTIMISERS and LEARNERS).
OPTIMISER_LABELS = {
    "rcga": "RCGA (the paper's)",
    "cmaes": "CMA-ES (pycma)",
    "ars": "ARS (evosax)",
    "openes": "OpenAI-ES (evosax)",
    "ppo": "PPO (stable-baselines3)",
}


def _optimisers(results: dict, summary: dict) -> None:
    """The optimisers on the paper's task (water, 2 joints): every optimiser's final distance
    and best fitness per trial (their wall times are run_timing's), and a two-sided
    Mann-Whitney test of its distances against the RCGA's, Holm-corrected over the
    optimisers; only when an optimiser other than the RCGA and CMA-ES ran (the optimisers
    experiment)."""

    from fluid_sim_node.config import WATER_DENSITY

    base = cell(WATER_DENSITY)
    present = {
        a: results[base if a == "rcga" else f"{base}-{a}"]
        for a in OPTIMISER_LABELS
        if (base if a == "rcga" else f"{base}-{a}") in results
    }
    if "rcga" not in present or not set(present) - {"rcga", "cmaes"}:
        return
    reference = [r["distance"] for r in present["rcga"]]
    rows, tested = {}, []
    for a, rs in present.items():
        d = [r["distance"] for r in rs]
        row = {
            "label": OPTIMISER_LABELS[a],
            "trials": len(rs),
            "episodes": rs[0]["evaluations"][-1],
            "distance": describe(d),
            "fitness": describe([r["best_fitness"] for r in rs]),
        }
        if a != "rcga" and len(d) >= 2 and len(reference) >= 2:
            row |= _against(d, reference)
            tested.append(a)
        rows[a] = row
    for a, p in zip(tested, holm([rows[a]["p"] for a in tested])):
        rows[a]["p_holm"] = p
    summary["optimisers"] = rows


def _claims_6_to_8(results: dict, summary: dict) -> None:
    """The claims the paper's text makes beyond the five (RULES.md section 1): 6, the lower
    the density the faster the fish oscillates (Spearman of the front joint's frequency against
    density over every trial of Table 3); 7, the mid-run elite (generation 100) against the
    final one, in air and water (Wilcoxon signed-rank, paired by trial); 8, the 3-joint fish
    swings wider and slower than the 5-joint fish (Mann-Whitney of the mean amplitude over the
    joints and of the front joint's frequency, Holm over the two), and both show claims 2-3."""
    from fluid_sim_node.config import PAPER_DENSITIES

    c6 = _against_density(results, lambda r: r["frequency_hz"][0])
    if c6:
        summary["claims"]["6"] = c6 | {
            "front_frequency_hz": {
                f"{d:g}": describe([r["frequency_hz"][0] for r in _cond(results, d, 2)])
                for d in PAPER_DENSITIES
                if _cond(results, d, 2)
            },
        }
    seven = _claim_7(results)
    if seven:
        summary["claims"]["7"] = seven
    eight = _claim_8(results)
    if eight:
        summary["claims"]["8"] = eight


def _claim_7(results: dict) -> dict:
    """Claim 7 per fluid (air, water): the mid-run elite against the final one, paired."""
    from scipy import stats

    from fluid_sim_node.config import PAPER_DENSITIES, WATER_DENSITY

    seven = {}
    for d in (PAPER_DENSITIES[0], WATER_DENSITY):
        pairs = [(r, m) for r in _cond(results, d, 2) if (m := r.get("_mid_run")) is not None]
        if len(pairs) < 2:
            continue
        entry = {"n": len(pairs), "generation": pairs[0][1]["generation"]}
        for key, pick in (
            ("distance", lambda x: x["distance"]),
            ("frequency_hz", lambda x: x["frequency_hz"][0]),
        ):
            final = np.array([pick(r) for r, _ in pairs])
            mid = np.array([pick(m) for _, m in pairs])
            diff = mid - final
            changed = np.abs(diff) > 1e-9 * np.maximum(1.0, np.abs(final))
            item = {  # a difference below rounding (the same elite, re-evaluated) is none
                "mid": describe(mid),
                "final": describe(final),
                "difference": describe(diff),
                "share_mid_greater": float(np.mean((diff > 0) & changed)),
                "share_mid_less": float(np.mean((diff < 0) & changed)),
                "share_equal": float(np.mean(~changed)),
            }
            if changed.sum() >= 1:
                res = stats.wilcoxon(mid[changed], final[changed])
                item |= {
                    "W": float(res.statistic),
                    "p": float(res.pvalue),
                    "n_changed": int(changed.sum()),
                }
            entry[key] = item
        seven[f"{d:g}"] = entry
    return seven


def _claim_8(results: dict) -> dict | None:
    """Claim 8: 3 against 5 joints in water (amplitude, frequency) and both topologies'
    shapes (claims 2-3); None with fewer than 2 trials of either."""
    from scipy import stats

    from fluid_sim_node.config import WATER_DENSITY

    j3, j5 = _cond(results, WATER_DENSITY, 3), _cond(results, WATER_DENSITY, 5)
    if len(j3) < 2 or len(j5) < 2:
        return None
    tests = {}
    for key, pick in (
        ("amplitude_deg", lambda r: float(np.mean(r["amplitude_deg"]))),
        ("frequency_hz", lambda r: r["frequency_hz"][0]),
    ):
        a, b = [pick(r) for r in j3], [pick(r) for r in j5]
        res = stats.mannwhitneyu(a, b, alternative="two-sided")
        tests[key] = {
            "median_3": float(np.median(a)),
            "median_5": float(np.median(b)),
            "U": float(res.statistic),
            "p": float(res.pvalue),
            "rank_biserial": float(2 * res.statistic / (len(a) * len(b)) - 1),  # + = 3 larger
        }
    for t, p in zip(tests.values(), holm([t["p"] for t in tests.values()])):
        t["p_holm"] = p
    shapes = {}
    for n, rs in ((3, j3), (5, j5)):
        shapes[str(n)] = {
            "share_front_to_back": float(np.mean([r["lag_s"] > 0 for r in rs])),
            "lag_s": describe([r["lag_s"] for r in rs]),
            "share_tail_larger": float(np.mean([r["amplitude_ratio"] > 1 for r in rs])),
            "amplitude_ratio": describe([r["amplitude_ratio"] for r in rs]),
            "share_unbend_faster": [
                float(np.mean([r["unbend_over_bend"][j] > 1 for r in rs])) for j in range(n)
            ],
            "unbend_over_bend": [
                describe([r["unbend_over_bend"][j] for r in rs]) for j in range(n)
            ],
        }
    return {"tests": tests, "shapes": shapes}


def run_facts(out: Path, results: dict | None = None, trials: int | None = None) -> dict:
    """The experiment's plan (experiment.json) and the trials finished of those planned (of
    the first `trials` of each condition, if given: then `plan` says so too)."""
    from ..grid import VARIANT_NAMES, conditions

    results = load_results(out) if results is None else results
    plan = json.loads(Path(out, "experiment.json").read_text())
    if trials is not None and trials < plan["trials"]:
        plan = dict(plan, trials=trials, trials_of_the_experiment=plan["trials"])
    planned = len(
        conditions(
            plan["kind"],
            plan.get("algorithm", "rcga"),
            plan.get("drag_model", "pressure"),
            plan.get("baselines", False),
            plan.get("densities"),
            plan.get("engine", "pybullet"),
            bodies=plan.get("bodies"),
            **{name: plan.get(name) for name in VARIANT_NAMES},
        )
    )
    return {
        "plan": plan,
        "conditions_planned": planned,
        "trials_planned": planned * plan["trials"],
        "trials_finished": sum(len(rs) for rs in results.values()),
    }
