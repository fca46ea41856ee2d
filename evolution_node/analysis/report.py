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

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..grid import ROBUSTNESS as ROBUSTNESS_VARIANTS
from ..grid import cell, robustness_variant

__all__ = ["ALPHA", "load_summaries", "values", "render", "verdict", "ReportError"]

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
    out["text"] = _optional(docs / "text" / "summary.json")
    out["rules"] = _optional(docs / "full" / "rules.json")  # RULES.md's verdicts (verdicts.py)
    out["limits"] = _optional(docs / "limits" / "limits.json")  # the sweeps (limits.py)
    out["optimisers"] = {
        "summary": _optional(docs / "optimisers" / "summary.json"),
        "plan": _optional(docs / "optimisers" / "experiment.json"),
        "timing": _optional(docs / "optimisers" / "timing.json"),
    }
    out["robustness"] = {
        name: {
            "summary": _optional(docs / "robustness" / name / "summary.json"),
            "plan": _optional(docs / "robustness" / name / "experiment.json"),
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


def _engines_table(full: dict, pyb: dict) -> str:
    rows = [
        "| condition | trials in both | PyBullet median [m] | MuJoCo median [m] | "
        "median abs. difference per trial [mm] | largest [mm] |",
        "|---|---|---|---|---|---|",
    ]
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
            f"| {name} | {len(both)} | {np.median(x):.4f} | {np.median(y):.4f} | "
            f"{np.median(d):.1f} | "
            f"{d.max():.1f} |"
        )
    return "\n".join(rows)


def _order(name: str) -> tuple:
    rho, j = name.split("-")[:2]
    return (int(j[1:]), float(rho[3:]), name)


def claim_parts(full: dict) -> dict[str, list[tuple[str, bool]]]:
    """The five claims' parts, each (what it says, whether it holds), from one experiment's
    summary by the file's rules: the claims' verdicts here and in the robustness table."""
    fc, c = full["conditions"], full["claims"]
    dens = [d for d in DENSITIES if cell(d, 2) in fc]
    out: dict[str, list[tuple[str, bool]]] = {}
    meds = [fc[cell(d, 2)]["distance"]["median"] for d in dens]
    out["1"] = [
        ("ρ < 0 significantly", c["1"]["spearman_rho"] < 0 and c["1"]["p"] < ALPHA),
        ("monotone medians", all(a > b for a, b in zip(meds, meds[1:]))),
    ]
    c2 = c["2"]
    ratios = {d: fc[cell(d, 2)]["amplitude_ratio"]["median"] for d in dens}
    tail_from = next((d for i, d in enumerate(dens) if all(ratios[e] > 1 for e in dens[i:])), None)
    out["2"] = [
        ("periodic", all(fc[cell(d, 2)]["frequency_hz"][0]["q1"] > 0 for d in dens)),
        ("wave front to back", c2["lag_s"]["median"] > 0 and c2["share_front_to_back"] > 0.5),
        (
            "larger tail in every fluid",
            c2["amplitude_ratio"]["median"] > 1
            and c2["share_tail_larger"] > 0.5
            and tail_from == dens[0],
        ),
    ]
    c3 = c["3"]
    out["3"] = [
        (f"joint {j}", u["median"] > 1 and sh > 0.5)
        for j, (u, sh) in enumerate(zip(c3["unbend_over_bend"], c3["share_unbend_faster"]))
    ]
    c4 = c["4"]
    out["4"] = [
        (_label(n), c4[n]["last"] > c4[n]["first"] and c4[n]["share_rising"] > 0.5)
        for n in sorted(c4, key=_order)
    ]
    tests = {(t["a"], t["b"]): t for t in c.get("5", [])}
    out["5"] = [
        ("3 > 2", bool(tests) and _direction(tests, 3, 2) == 1),
        ("5 < 2", bool(tests) and _direction(tests, 2, 5) == 1),
    ]
    return out


def _claim_verdict(x: "_Summaries", claim: str) -> str:
    return verdict([ok for _, ok in claim_parts(x.full)[claim]])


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
    _paper_beside(x, s.get("rules"), v)
    return v


#: The paper's results, sentence by sentence (RULES.md section 1 quotes them whole): its
#: figure, the claim, and what this replication measures for it.
PAPER_SENTENCES = (
    (
        "1",
        "Fig. 9",
        "the smaller the density, the farther the model moves forward",
        "final distance, Spearman over the six fluids",
    ),
    (
        "2",
        "Fig. 10-15",
        "bodies oscillate periodically, the angle propagates from front to "
        "back, the tail oscillates much more",
        "wave and tail/front amplitude over the fluids",
    ),
    (
        "3",
        "Fig. 16",
        "unbending (omega_2, omega_4) is faster than bending (omega_1, omega_3)",
        "unbend/bend speed per joint, water",
    ),
    (
        "4",
        "Fig. 18, 20",
        "evolution acquires the behaviour: the best rises over the generations",
        "median best-so-far fitness, first to last generation",
    ),
    (
        "5",
        "Fig. 23",
        "3 joints move farther than 2; 5 joints do not move farther than 2",
        "final distance in water, 2 / 3 / 5 joints",
    ),
    (
        "6",
        "text, Fig. 9-15",
        "the smaller the density, the faster the body oscillates",
        "front joint's frequency, Spearman over the fluids",
    ),
    (
        "7",
        "Fig. 17-20",
        "the mid-run elite oscillates faster in air yet moves less far; in "
        "water too it moves less far",
        "generation-100 elite against the final, paired",
    ),
    (
        "8",
        "text, Fig. 24-25",
        "3 joints oscillate widely and slowly, 5 joints narrowly and "
        "fast; both keep the wave, the larger tail, the faster unbending",
        "amplitude and frequency, 3 against 5 joints, water",
    ),
)


def _paper_beside(x: "_Summaries", judged: dict | None, v: dict) -> None:
    """One table: each result sentence of the paper, the measure here, its numbers, both
    verdicts (the older rules', and RULES.md's where the grid has been measured for it)."""
    full = x.full["conditions"]

    def dist(name: str) -> str:
        return _miqr(full[name]["distance"]) + " m" if name in full else "-"

    numbers = {
        "1": f"air {dist('rho1.2-j2')}, water {dist(f'rho{WATER}-j2')}; Spearman ρ = "
        f"{v.get('c1_rho', '-')}, p = {v.get('c1_p', '-')}",
        "2": f"front to back in {v.get('c2_ftb', '-')} of the trials; tail/front amplitude "
        f"{v.get('c2_ratio', '-')}",
        "3": f"unbend/bend in water, front / tail joint: {v.get('c3_water', '-')}",
        "4": v.get("c4_curves", "-"),
        "5": f"2 / 3 / 5 joints: {dist(f'rho{WATER}-j2')} / {dist(f'rho{WATER}-j3')} / "
        f"{dist(f'rho{WATER}-j5')}",
        "6": v.get("c6_stats", "-"),
        "7": f"water: the final elite {v.get('c7_water_gap', '-')} farther (median)",
        "8": v.get("c8_tests", "-"),
    }
    rows = [
        "| # | paper | the paper says | measured here as | numbers (median [IQR]) | verdict "
        "(older rules) | verdict (RULES.md) |",
        "|---|---|---|---|---|---|---|",
    ]
    claims = (judged or {}).get("claims", {})
    for claim, fig, says, measure in PAPER_SENTENCES:
        by_rules = claims.get(claim, {}).get("verdict", "not yet measured")
        rows.append(
            f"| {claim} | {fig} | {says} | {measure} | {numbers[claim]} | "
            f"{v.get(f'c{claim}_verdict', '-')} | {by_rules} |"
        )
    v["paper_beside"] = "\n".join(rows)


def _by_the_rules(judged: dict | None, v: dict) -> None:
    """The claims' verdicts under docs/replication/RULES.md (analysis/verdicts.py's rules.json),
    beside the verdicts of the older rules above."""
    if not judged:
        v["rules_block"] = (
            "Not yet computed: the grid's trials are to be measured from their genomes "
            "(`make replication-rules`)."
        )
        return
    trials = ", ".join(f"{k} {n}" for k, n in sorted(judged["trials"].items()))
    rows = [
        f"Trials: {trials}.",
        "",
        "| claim | verdict by RULES.md | verdict by the older rules (above) | parts that do not "
        "hold |",
        "|---|---|---|---|",
    ]
    for claim in sorted(judged["claims"], key=int):
        c = judged["claims"][claim]
        failing = [
            f"{p['part']} ({p['condition']}: {p['outcome']})"
            for p in c["parts"]
            if p["outcome"] != "holds"
        ]
        rows.append(
            f"| {claim} | {c['verdict']} | {v.get(f'c{claim}_verdict', '-')} | "
            f"{'; '.join(failing) or 'none'} |"
        )
    rows += [
        "",
        "How the evolved fish swim against the biological range (Taylor, Nudds & Thomas 2003: "
        "efficient swimmers and flyers cruise at a Strouhal number St = f A / U of 0.2-0.4, A the "
        "trailing edge's peak-to-peak excursion, U the speed); the stride is the distance a tail "
        "beat in body lengths (medians over the trials):",
        "",
        "| condition | Strouhal number | stride, body lengths |",
        "|---|---|---|",
    ]
    for name, m in judged.get("swimming", {}).items():
        rows.append(f"| {name} | {m['strouhal']:.2f} | {m['stride_body_lengths']:.2f} |")
    v["rules_block"] = "\n".join(rows)


def _limits(judged: dict | None, v: dict) -> None:
    """The actuator-limit sweeps (analysis/limits.py's limits.json): claim 1 per row, claims
    2-3 per cell, counted."""
    if not judged:
        v["limits_block"] = "Not yet run (`make replication-limits`)."
        return
    rows = [
        "| torque per joint, N m | speed cap, rad/s | trials a cell | claim 1 | claim 2 holds in "
        "| claim 3 holds in | distance air / water, m |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in judged["rows"]:
        cells = [
            c
            for c in judged["cells"]
            if (c["joint_torque"], c["max_joint_speed"])
            == (r["joint_torque"], r["max_joint_speed"])
        ]
        air = next((c for c in cells if c["fluid_density"] == 1.2), None)
        water = next((c for c in cells if c["fluid_density"] == 998.2), None)
        n = sorted({c["trials"] for c in cells})
        rows.append(
            f"| {r['joint_torque']:g} | {r['max_joint_speed']:g} | "
            f"{'-'.join(str(k) for k in (n[0], n[-1]) if k) if len(n) > 1 else n[0]} | "
            f"{r['claim1']} | {sum(c['claim2'] == 'holds' for c in cells)} of {len(cells)} | "
            f"{sum(c['claim3'] == 'holds' for c in cells)} of {len(cells)} | "
            f"{air['distance']['median'] if air else float('nan'):.3f} / "
            f"{water['distance']['median'] if water else float('nan'):.3f} |"
        )
    v["limits_block"] = "\n".join(rows) + "\n\n" + _density_claim_sentence(judged)


def _density_claim_sentence(judged: dict) -> str:
    """What the paper's density claim becomes at the default speed cap, in one sentence from
    the sweep's rows: the torques where claim 1 holds and those where it does not, with the
    dimensionless torque Pi of their water and air fish."""
    rows = [r for r in judged["rows"] if r["max_joint_speed"] == 12.0]
    pi = {
        (c["joint_torque"], c["fluid_density"]): c["pi"]
        for c in judged["cells"]
        if c["max_joint_speed"] == 12.0
    }

    def spans(rs):
        return ", ".join(
            f"{r['joint_torque']:g} N m (Π {pi.get((r['joint_torque'], 998.2), float('nan')):.2g}"
            f" in water to {pi.get((r['joint_torque'], 1.2), float('nan')):.2g} in air)"
            for r in rs
        )

    held = [r for r in rows if r["claim1"] == "holds"]
    not_held = [r for r in rows if r["claim1"] != "holds"]
    if not rows:
        return ""
    return (
        "**What the density claim becomes.** With the body as dense as the fluid, a fish's "
        "motion depends on the torque only through τ/ρ (inertia, drag and buoyancy all scale "
        "with ρ; tests/test_fluid_physics.py checks it to 1e-9 m), so every fluid's fish lie on "
        "one curve of Π = τ/(ρ C_D S l³ ω_ref²) (fig_limits_collapse.png), and at the default "
        f"speed cap claim 1 holds at {spans(held) or 'no torque'} and not at "
        f"{spans(not_held) or 'no torque'}: the lower the density the farther the fish only "
        "where the six fluids' Π straddle the rise of that curve, that is where one torque "
        "limits the denser fluids' fish and not the lighter ones'."
    )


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
            fc.get("rho1.2-j2"),
            fc[cell(WATER, 2)],
            _direction(tests, 3, 2),
            _direction(tests, 2, 5),
        )


def _the_run(x: _Summaries, v: dict) -> None:
    """The fields of the run."""
    run, plan, timing, fc, rplan = x.run, x.plan, x.timing, x.fc, x.rplan
    n_done, n_plan = run["trials_finished"], run["trials_planned"]
    v["full_scale"] = (
        f"{plan['trials']} trials x {plan['generations']} generations x {plan['population']}"
    )
    v["full_engine"] = {"mujoco": "MuJoCo", "pybullet": "PyBullet"}[plan.get("engine", "pybullet")]
    per = sorted({c["trials"] for c in fc.values()})
    if n_done == n_plan:
        v["full_status"] = f"complete, all {n_plan} trials"
        v["full_status_long"] = (
            f"All {n_plan} trials are finished ({len(fc)} conditions x {plan['trials']})."
        )
    else:
        v["full_status"] = f"{n_done} of {n_plan} trials"
        v["full_status_long"] = (
            f"{n_done} of the {n_plan} trials are finished ({per[0]}-{per[-1]} a condition: "
            "trials run "
            "trial-major, trial k of every condition before trial k + 1). The rest continues with "
            "the same "
            "command: finished trials are skipped, an unfinished one continues from its saved "
            "state."
        )
    v["full_trials_per_condition"] = f"{per[0]}" if len(per) == 1 else f"{per[0]}-{per[-1]}"
    hours = timing["running_s"] / 3600
    v["full_running"] = f"{int(hours)} h {round((hours % 1) * 60):02d} min"
    v["full_rate"] = f"{timing['trials_per_hour']:.0f}"
    v["full_fish_steps"] = f"{timing['fish_steps_per_s']:,.0f}".replace(",", " ")
    v["full_stops"] = (
        ""
        if timing["stops"] == 0
        else f", not counting {timing['stops']} stop{'s' if timing['stops'] > 1 else ''} "
        "of the run in between"
    )
    v["full_projection"] = f"{n_plan / timing['trials_per_hour']:.1f}"
    v["full_goal_met"] = "met" if n_plan / timing["trials_per_hour"] < 2 else "**not met**"
    v["reduced_plan"] = rplan
    v["reduced_scale"] = (
        f"{rplan['trials']} trials x {rplan['generations']} generations x {rplan['population']}"
    )


def _the_engines(x: _Summaries, v: dict) -> None:
    """The fields of the engines."""
    full, pyb, fc, rc, rplan = x.full, x.pyb, x.fc, x.rc, x.rplan
    v["engines_table"] = _engines_table(full, pyb)
    pyb_n = sum(c["trials"] for c in pyb["conditions"].values())
    v["pybullet_trials"] = str(pyb_n)
    v["scale_change"] = "; ".join(
        f"{_label(name)} {fc[name]['distance']['median']:.3f} "
        f"({rc[name]['distance']['median']:.3f} at "
        f"{rplan['generations']})"
        for name in sorted(fc, key=_order)
        if name in rc
    )
    later = [
        name
        for name in sorted(fc, key=_order)
        if _rise_after(full["curves"][name], rplan["generations"]) > 0.01
    ]
    v["still_improving"] = _list([_label(n) for n in later]) if later else "no condition"


def _claim_1(x: _Summaries, v: dict) -> None:
    """The fields of claim 1."""
    full, red, fc, dens, air, water = x.full, x.red, x.fc, x.dens, x.air, x.water
    c1 = full["claims"]["1"]
    meds = [fc[cell(d, 2)]["distance"]["median"] for d in dens]
    monotone = all(a > b for a, b in zip(meds, meds[1:]))
    v["c1_table_head"] = "| fluid (kg/m³) | " + " | ".join(dens) + " |\n|---|" + "---|" * len(dens)
    v["c1_table_dist"] = (
        "| final best distance in 5 s, median [IQR] (m) | "
        + " | ".join(_miqr(fc[cell(d, 2)]["distance"]) for d in dens)
        + " |"
    )
    v["c1_table_gait"] = (
        "| best sine gait of the sweep (m) | "
        + " | ".join(_gait(fc[cell(d, 2)]["best_sine_gait"]) for d in dens)
        + " |"
    )
    v["c1_rho"], v["c1_p"], v["c1_n"] = (
        f"{c1['spearman_rho']:.3f}".replace("-", "−"),
        _g(c1["p"]),
        str(c1["n"]),
    )
    r1 = red["claims"]["1"]
    v["c1_reduced"] = f"ρ = {r1['spearman_rho']:.3f}, p = {_g(r1['p'])}, n = {r1['n']}".replace(
        "-0.", "−0."
    )
    v["c1_monotone"] = (
        "Strictly monotone in the medians" if monotone else "Not monotone in the medians"
    )
    gains = [
        fc[cell(d, 2)]["distance"]["median"] / fc[cell(d, 2)]["best_sine_gait"]["distance"] - 1
        for d in dens
    ]
    v["c1_gait_gain"] = (
        f"the evolved fish beat the best sine gait in every fluid, by {100 * min(gains):.0f}-"
        f"{100 * max(gains):.0f} %"
        if min(gains) > 0
        else f"the evolved fish beat the best sine gait in {sum(g > 0 for g in gains)} of "
        f"{len(gains)} fluids"
    )
    v["c1_verdict"] = _claim_verdict(x, "1")
    v["c1_water_gait"] = (
        f"{water['frequency_hz'][0]['median']:.2f} Hz, "
        f"±{water['amplitude_deg'][0]['median']:.0f}° "
        f"front, ±{water['amplitude_deg'][-1]['median']:.0f}° tail"
    )
    if air:
        f = air["frequency_hz"][0]
        a = air["amplitude_deg"][0]
        v["c1_air_gait"] = (
            f"a {f['q1']:.1f}-{f['q3']:.1f} Hz oscillation (interquartile range over the trials) "
            f"of ±{a['q1']:.0f}-{a['q3']:.0f}°"
        )
    else:
        v["c1_air_gait"] = "(no air trials)"


def _claim_2(x: _Summaries, v: dict) -> None:
    """The fields of claim 2."""
    full, red, fc, dens, air, water = x.full, x.red, x.fc, x.dens, x.air, x.water
    c2, r2 = full["claims"]["2"], red["claims"]["2"]
    v["c2_n"] = str(c2["lag_s"]["n"])
    v["c2_lag"] = f"{_miqr(c2['lag_s'])}"
    v["c2_ftb"] = _pct(c2["share_front_to_back"])
    v["c2_ratio"] = _miqr(c2["amplitude_ratio"], ".2f")
    v["c2_larger"] = _pct(c2["share_tail_larger"])
    v["c2_water"] = (
        f"in water the lag is {water['lag_s']['median']:.3f} s and the tail/front ratio "
        f"{water['amplitude_ratio']['median']:.2f}"
    )
    if air:
        v["c2_air"] = (
            f"in air the lag is {air['lag_s']['median']:.3f} s "
            f"({air['lag_s']['median'] * 60:.0f} control steps) and the ratio "
            f"{air['amplitude_ratio']['median']:.2f}"
        )
    else:
        v["c2_air"] = ""
    ratios = {d: fc[cell(d, 2)]["amplitude_ratio"]["median"] for d in dens}
    lags = {d: fc[cell(d, 2)]["lag_s"]["median"] for d in dens}
    tail_from = next((d for i, d in enumerate(dens) if all(ratios[e] > 1 for e in dens[i:])), None)
    wave_all = all(lag > 0 for lag in lags.values())
    v["c2_wave_fluids"] = (
        "the median lag is positive in every fluid"
        if wave_all
        else "the median lag is positive in " + _list([f"{d} kg/m³" for d in dens if lags[d] > 0])
    )
    per_fluid = ", ".join(f"{d}: {ratios[d]:.3f}" for d in dens)
    if tail_from == dens[0]:
        v["c2_tail_fluids"] = (
            f"the median tail/front ratio is above 1 in every fluid ({per_fluid})"
        )
    elif tail_from is None:
        v["c2_tail_fluids"] = (
            f"the median tail/front ratio is not above 1 even in water ({per_fluid})"
        )
    else:
        v["c2_tail_fluids"] = (
            f"the median tail/front ratio is above 1 only from {tail_from} kg/m³ on ({per_fluid})"
        )
    wave = c2["lag_s"]["median"] > 0 and c2["share_front_to_back"] > 0.5
    tail = (
        c2["amplitude_ratio"]["median"] > 1
        and c2["share_tail_larger"] > 0.5
        and tail_from == dens[0]
    )
    v["c2_parts"] = (
        f"the wave from front to back {'holds' if wave else 'does not hold'}; the larger tail "
        + (
            "holds"
            if tail
            else "holds in the pooled trials but not in every fluid"
            if c2["amplitude_ratio"]["median"] > 1 and c2["share_tail_larger"] > 0.5
            else "does not hold"
        )
    )
    freq = [fc[cell(d, 2)]["frequency_hz"][0] for d in dens]
    periodic = all(f["q1"] > 0 for f in freq)
    v["c2_periodic"] = (
        f"Every evolved fish oscillates periodically (all six panels; the front joint's dominant "
        f"frequency, median by fluid, {min(f['median'] for f in freq):.2f}-"
        f"{max(f['median'] for f in freq):.2f} Hz)"
        if periodic
        else "Not every evolved fish oscillates (a quarter or more of some fluid's trials have no "
        "dominant frequency)"
    )
    v["c2_verdict"] = _claim_verdict(x, "2")
    v["c2_reduced"] = (
        f"lag {r2['lag_s']['median']:.3f} s, front to back in {_pct(r2['share_front_to_back'])}, "
        f"ratio {r2['amplitude_ratio']['median']:.2f}, larger in {_pct(r2['share_tail_larger'])}"
    )
    j5 = fc.get(cell(WATER, 5))
    if j5:
        lag5 = j5["lag_s"]["median"]
        v["c2_j5"] = (
            f"The 5-joint fish's lag from the first to the last joint is {_signed(lag5)} s median "
            f"[{_signed(j5['lag_s']['q1'])}, {_signed(j5['lag_s']['q3'])}]: "
            + (
                "its wave runs front to back too."
                if lag5 > 0
                else "between its end joints the wave runs from tail to head in most trials, a "
                "different gait from the 2-joint fish's."
            )
        )
    else:
        v["c2_j5"] = ""


def _claim_3(x: _Summaries, v: dict) -> None:
    """The fields of claim 3."""
    full, red, fc, dens, water = x.full, x.red, x.fc, x.dens, x.water
    c3, r3 = full["claims"]["3"], red["claims"]["3"]
    k = len(c3["unbend_over_bend"])
    names = [
        f"joint {j}" + (" (front)" if j == 0 else " (the tail)" if j == k - 1 else "")
        for j in range(k)
    ]
    v["c3_joints"] = "; ".join(
        f"{n} {_miqr(d, '.2f')}, above 1 in {_pct(sh)}"
        for n, d, sh in zip(names, c3["unbend_over_bend"], c3["share_unbend_faster"])
    )
    exceptions = [
        f"joint {j} at {d} kg/m³ ({u['median']:.2f})"
        for d in dens
        for j, u in enumerate(fc[cell(d, 2)]["unbend_over_bend"])
        if u["median"] <= 1
    ]
    v["c3_exceptions"] = (
        "The per-fluid medians are above 1 for both joints in every fluid."
        if not exceptions
        else "The per-fluid medians are at or below 1 for " + _list(exceptions) + "."
    )
    v["c3_water"] = " / ".join(f"{u['median']:.2f}" for u in water["unbend_over_bend"])
    v["c3_reduced"] = (
        " and ".join(f"{u['median']:.2f}" for u in r3["unbend_over_bend"])
        + ", above 1 in "
        + " and ".join(_pct(x) for x in r3["share_unbend_faster"])
    )
    v["c3_verdict"] = _claim_verdict(x, "3")


def _claim_4(x: _Summaries, v: dict) -> None:
    """The fields of claim 4."""
    full = x.full
    c4 = full["claims"]["4"]
    v["c4_curves"] = "; ".join(
        f"{_label(n)} {c4[n]['first']:.1f} → {c4[n]['last']:.1f}" for n in sorted(c4, key=_order)
    )
    shares = [c4[n]["share_rising"] for n in c4]
    v["c4_rising"] = (
        "It rises in every trial of every condition"
        if min(shares) == 1
        else f"It rises in {_pct(min(shares))}-{_pct(max(shares))} of the trials of a condition"
    )
    early = {n: _share_by(full["curves"][n], 25) for n in c4}
    v["c4_early"] = (
        f"{_pct(min(early.values()))}-{_pct(max(early.values()))} of the median curve's rise "
        "comes in the "
        "first 25 generations"
    )
    v["c4_verdict"] = _claim_verdict(x, "4")


def _claim_5(x: _Summaries, v: dict) -> None:
    """The fields of claim 5."""
    full, red, fc, d32, d25 = x.full, x.red, x.fc, x.d32, x.d25
    topo = {n: fc.get(cell(WATER, n)) for n in (2, 3, 5)}
    v["c5_table"] = (
        "| joints | 2 | 3 | 5 |\n|---|---|---|---|\n| distance, median [IQR] (m) | "
        + " | ".join(_miqr(topo[n]["distance"]) for n in (2, 3, 5))
        + " |"
    )
    tests = {(t["a"], t["b"]): t for t in full["claims"]["5"]}
    v["c5_n"] = "/".join(str(topo[n]["trials"]) for n in (2, 3, 5))
    v["c5_tests"] = _tests_text(tests)
    v["c5_3v2"] = {1: "holds", 0: "is not significant", -1: "is reversed significantly"}[d32]
    v["c5_5v2"] = {
        1: "holds",
        0: "is not significant",
        -1: "does not hold, and the opposite holds significantly",
    }[d25]
    t2 = np.array(topo[2]["per_trial"]["distance"])
    t3 = np.array(topo[3]["per_trial"]["distance"])
    t5 = np.array(topo[5]["per_trial"]["distance"])
    v["c5_3_beat"] = f"{int((t3 > t2.max()).sum())} of {t3.size}"
    v["c5_5_beat2"] = f"{int((t5 > t2.max()).sum())} of {t5.size}"
    v["c5_5_beat3"] = f"{int((t5 > t3.max()).sum())} of {t5.size}"
    v["c5_5_range"] = f"{t5.min():.3f}-{t5.max():.3f}"
    v["c5_2_range"] = f"{t2.min():.3f}-{t2.max():.3f}"
    v["c5_3_range"] = f"{t3.min():.3f}-{t3.max():.3f}"
    v["c5_verdict"] = _claim_verdict(x, "5")
    r5 = {(t["a"], t["b"]): t for t in red["claims"]["5"]}
    v["c5_reduced"] = f"Holm p = {_g(r5[(2, 5)]['p_holm'])}" if (2, 5) in r5 else "not tested"


def _torque_study(x: _Summaries, v: dict) -> None:
    """The fields of the sensitivity study: the torque per joint."""
    s, fc, d32, d25 = x.s, x.fc, x.d32, x.d25
    tq = s["torque"]
    tplan, tc = tq["run"]["plan"], tq["conditions"]
    budget = tplan["total_torque"]
    v["t_budget"] = f"{budget:g}"
    v["t_scale"] = (
        f"{tplan['trials']} trials x {tplan['generations']} generations x {tplan['population']}, "
        + (
            "complete"
            if tq["run"]["trials_finished"] == tq["run"]["trials_planned"]
            else f"{tq['run']['trials_finished']} of {tq['run']['trials_planned']} trials finished"
        )
    )
    joints = [n for n in (2, 3, 5) if cell(WATER, n) in tc]

    def row(label, cell):
        return f"| {label} | " + " | ".join(cell(n) for n in joints) + " |"

    v["t_table"] = "\n".join(
        [
            "| joints | " + " | ".join(str(n) for n in joints) + " |",
            "|---|" + "---|" * len(joints),
            row("torque limit per joint (N m)", lambda n: f"{budget / n:.4g}"),
            row(
                f"distance, median [IQR] (m), {budget:g} N m shared",
                lambda n: _miqr(tc[cell(WATER, n)]["distance"]),
            ),
            row(
                "the grid's, 0.01 N m a joint (m)",
                lambda n: _miqr(fc[cell(WATER, n)]["distance"]),
            ),
            row(
                "best sine gait, shared torque (m)",
                lambda n: _gait(tc[cell(WATER, n)]["best_sine_gait"]),
            ),
        ]
    )
    a2, b2 = tc.get(cell(WATER, 2)), fc[cell(WATER, 2)]
    same = 0
    if a2 is not None and budget / 2 == 0.01:
        mine = dict(zip(a2["per_trial"]["trial"], a2["per_trial"]["distance"]))
        grid = dict(zip(b2["per_trial"]["trial"], b2["per_trial"]["distance"]))
        common = sorted(set(mine) & set(grid))
        same = sum(mine[k] == grid[k] for k in common)
        v["t_j2_same"] = (
            f"; {same} of its {len(common)} trials land on the grid's final distance bit for bit, "
            "run again by a later version of the code"
        )
    else:
        v["t_j2_same"] = ""
    ttests = {(t["a"], t["b"]): t for t in tq["claims"].get("5", [])}
    if ttests:
        t32, t25 = _direction(ttests, 3, 2), _direction(ttests, 2, 5)
        v["t_tests"] = _tests_text(ttests)
        v["t_3v2"] = {1: "holds", 0: "is not significant", -1: "is reversed significantly"}[t32]
        v["t_5v2"] = {1: "holds", 0: "is not significant", -1: "is reversed significantly"}[t25]
        v["t_verdict"] = verdict([t32 == 1, t25 == 1])
        if {(d32, d25), (t32, t25)} == {(1, -1), (-1, 1)}:
            v["t_both"] = (
                "Neither rule gives both halves of claim 5: the same torque per joint gives the "
                "paper's "
                '"3 farther than 2" and reverses "5 less far than 2", a shared torque the other '
                "way "
                "round. A fish whose total torque grows with its joints, but more slowly than "
                "their "
                "number, could sit between the two; the paper does not say, and that was not run."
            )
        else:
            v["t_both"] = ""
    else:
        v["t_tests"], v["t_3v2"], v["t_5v2"], v["t_verdict"] = (
            "not yet computed",
            "–",
            "–",
            "not yet tested",
        )
        v["t_both"] = ""


def _optimisers(x: "_Summaries", v: dict) -> None:
    """The optimisers on the paper's task: the table and its reading (`make optimisers`)."""
    summary, plan = x.s["optimisers"]["summary"], x.s["optimisers"]["plan"]
    from .replication import OPTIMISER_LABELS

    saved = (summary or {}).get("optimisers") or {}
    rows = {a: saved[a] for a in OPTIMISER_LABELS if a in saved}  # the file's order
    if not rows or plan is None:
        v["opt_scale"] = "not run yet"
        v["opt_table"] = "Not run yet: `make optimisers` (and `make optimisers-ppo`)."
        v["opt_reading"] = ""
        return
    v["opt_scale"] = (
        f"{plan['trials']} seeds x {plan['generations']} generations x {plan['population']} "
        f"({plan['generations'] * plan['population']} episodes each), "
        f"{plan.get('engine', 'pybullet')}"
    )
    lines = [
        "| optimiser | trials | episodes | final distance [m], median [IQR] | best return "
        "(fitness) | vs RCGA: Mann–Whitney p, Holm | rank-biserial | wall time per trial |",
        "|---|---|---|---|---|---|---|---|",
    ]
    walls = (x.s["optimisers"]["timing"] or {}).get("wall_s_per_condition", {})
    for a, r in rows.items():
        test = (
            (f"{r['p']:.2g}, {r['p_holm']:.2g}", f"{r['rank_biserial']:+.2f}")
            if "p" in r
            else ("–", "–")
        )
        w = walls.get(cell(WATER, 2) if a == "rcga" else cell(WATER, 2, algorithm=a))
        wall = f"{w['median'] / 60:.1f} min" if w and w["n"] else "–"
        lines.append(
            f"| {r['label']} | {r['trials']} | {r['episodes']} | {_miqr(r['distance'])} | "
            f"{_miqr(r['fitness'], '.1f')} | {test[0]} | {test[1]} | {wall} |"
        )
    v["opt_table"] = "\n".join(lines)
    ranked = sorted(rows, key=lambda a: -rows[a]["distance"]["median"])
    worse = [
        rows[a]["label"]
        for a in rows
        if "p_holm" in rows[a] and rows[a]["p_holm"] < ALPHA and rows[a]["rank_biserial"] < 0
    ]
    better = [
        rows[a]["label"]
        for a in rows
        if "p_holm" in rows[a] and rows[a]["p_holm"] < ALPHA and rows[a]["rank_biserial"] > 0
    ]
    from math import comb

    counts = {a: r["trials"] for a, r in rows.items()}
    partial = ""
    if min(counts.values()) < plan["trials"]:
        n_ref = counts.get("rcga", 0)
        floor = min(
            (2 / comb(n + n_ref, n) for a, n in counts.items() if a != "rcga" and n and n_ref),
            default=1.0,
        )
        so_far = ", ".join(f"{rows[a]['label'].split(' (')[0]} {n}" for a, n in counts.items())
        m = sum(1 for a in counts if a != "rcga")  # Holm: the smallest p times the tests
        verdict = (
            "so a difference cannot be significant yet"
            if floor * m >= 0.05
            else "so a difference can be significant, but the tests are provisional until "
            "every optimiser has its planned trials"
        )
        partial = (
            f"**Partial**: {so_far} "
            f"of {plan['trials']} trials so far (`make optimisers-ppo` continues them). At "
            f"these numbers the smallest p a two-sided Mann–Whitney test can give is "
            f"{floor:.2g} ({floor * m:.2g} after Holm's correction over the {m} tests), "
            f"{verdict}. "
        )
    ppo_note = ""
    if "ppo" in rows and "rcga" in rows:
        ppo, ref = rows["ppo"], rows["rcga"]
        if ppo["distance"]["median"] < 0.1 * ref["distance"]["median"]:
            ppo_note = (
                f"PPO's final fish (its deterministic policy, the mean action) swims "
                f"{1000 * ppo['distance']['median']:.1f} mm, although its best training episode "
                f"(a stochastic one) returned {ppo['fitness']['median']:.1f} against the RCGA's "
                f"{ref['fitness']['median']:.1f}: at this budget and these settings it does not "
                "learn to swim (the fish of its training episodes moved with its exploration's "
                "noise, which its mean action does not keep; docs/gymnasium.md, "
                '"PPO learns from the credited reward", for why it did not learn from the '
                "environment's). "
            )
    v["opt_reading"] = (
        partial
        + ppo_note
        + f"By median final distance: {', '.join(rows[a]['label'] for a in ranked)}. "
        + (f"Significantly farther than the RCGA: {', '.join(better)}. " if better else "")
        + (f"Significantly less far: {', '.join(worse)}. " if worse else "")
        + (
            "No optimiser differs significantly from the RCGA. "
            if not better and not worse
            else ""
        )
        + ("PPO not run yet (`make optimisers-ppo`)." if "ppo" not in rows else "")
    ).strip()


def _baselines(x: _Summaries, v: dict) -> None:
    """The fields of baselines (the reduced run)."""
    rc, rplan = x.rc, x.rplan
    cma, rga, paper = (
        rc.get(cell(WATER, 2, algorithm="cmaes")),
        rc[cell(WATER, 2)],
        rc.get(cell(WATER, 2, drag_model="paper")),
    )
    v["b_budget"] = f"{rplan['generations']} x {rplan['population']}"
    v["b_cmaes"] = (
        (
            f"CMA-ES {_miqr(cma['distance'])} m, RCGA {_miqr(rga['distance'])}; best-so-far "
            "fitness "
            f"{cma['fitness']['median']:.1f} vs {rga['fitness']['median']:.1f}. "
            + (
                "The paper's GA is slightly better on this problem at this budget."
                if rga["fitness"]["median"] > cma["fitness"]["median"]
                else "CMA-ES is at least as good on this problem at this budget."
            )
        )
        if cma
        else "not run"
    )
    v["b_paper"] = (
        (
            f"evolution reaches {_miqr(paper['distance'])} m in 5 s, "
            f"{rga['distance']['median'] / paper['distance']['median']:.0f} times less than under "
            "the pressure "
            "law; the best sine gait under it moves "
            f"{1000 * paper['best_sine_gait']['distance']:.0f} mm"
        )
        if paper
        else "not run"
    )
    r3j, r5j = rc.get(cell(WATER, 3)), rc.get(cell(WATER, 5))
    wins = [
        n
        for n, c in rc.items()
        if "best_sine_gait" in c
        and not n.endswith("-paper")
        and c["distance"]["median"] > c["best_sine_gait"]["distance"]
    ]
    scored = [n for n, c in rc.items() if "best_sine_gait" in c and not n.endswith("-paper")]
    v["b_gaits"] = (
        f"the evolved fish beat the best of the {len(rga['best_sine_gait']['sweep'])} sine gaits "
        "in "
        + (
            "every condition"
            if len(wins) == len(scored)
            else f"{len(wins)} of {len(scored)} conditions"
        )
        + (
            f" (3 joints {r3j['distance']['median']:.3f} vs "
            f"{r3j['best_sine_gait']['distance']:.3f}, "
            f"5 joints {r5j['distance']['median']:.3f} vs {r5j['best_sine_gait']['distance']:.3f})"
            if r3j and r5j
            else ""
        )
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


def text_claim_parts(text: dict) -> dict[str, list[tuple[str, bool]]]:
    """Claims 6-8's parts (what each says, whether it holds) from the summary of the grid run
    with the trials' full records, by the file's rules (a paired comparison holds when its
    Wilcoxon p is below ALPHA and more trials move the claimed way than the other)."""
    c = text["claims"]
    out: dict[str, list[tuple[str, bool]]] = {}
    if "6" in c:
        dens = [d for d in DENSITIES if d in c["6"]["front_frequency_hz"]]
        meds = [c["6"]["front_frequency_hz"][d]["median"] for d in dens]
        out["6"] = [
            ("ρ < 0 significantly", c["6"]["spearman_rho"] < 0 and c["6"]["p"] < ALPHA),
            ("monotone medians", all(a > b for a, b in zip(meds, meds[1:]))),
        ]
    seven = c.get("7", {})

    def paired(fluid: str, key: str, sign: int) -> bool:
        t = seven.get(fluid, {}).get(key)
        if not t or "p" not in t:
            return False
        more, less = t["share_mid_greater"], t["share_mid_less"]
        return t["p"] < ALPHA and (more > less if sign > 0 else less > more)

    if seven:
        out["7"] = [
            ("air: the mid-run elite oscillates faster", paired("1.2", "frequency_hz", +1)),
            ("air: it moves less far", paired("1.2", "distance", -1)),
            ("water: it moves less far", paired(WATER, "distance", -1)),
        ]
    if "8" in c:
        t, sh = c["8"]["tests"], c["8"]["shapes"]
        amp, frq = t["amplitude_deg"], t["frequency_hz"]
        out["8"] = [
            ("3 joints swing wider", amp["p_holm"] < ALPHA and amp["rank_biserial"] > 0),
            ("5 joints oscillate faster", frq["p_holm"] < ALPHA and frq["rank_biserial"] < 0),
        ]
        for n in ("3", "5"):
            x = sh[n]
            out["8"] += [
                (
                    f"{n} joints: wave front to back",
                    x["lag_s"]["median"] > 0 and x["share_front_to_back"] > 0.5,
                ),
                (
                    f"{n} joints: larger tail",
                    x["amplitude_ratio"]["median"] > 1 and x["share_tail_larger"] > 0.5,
                ),
                (
                    f"{n} joints: faster unbending at every joint",
                    all(
                        u["median"] > 1 and f > 0.5
                        for u, f in zip(x["unbend_over_bend"], x["share_unbend_faster"])
                    ),
                ),
            ]
    return out


def _text_scale(text: dict) -> str:
    plan, fc = text["run"]["plan"], text["conditions"]
    per = sorted({c["trials"] for c in fc.values()})
    done = text["run"]["trials_finished"] == text["run"]["trials_planned"]
    return f"{plan['generations']} generations x {plan['population']}, " + (
        f"all {plan['trials']} trials of every condition"
        if done
        else f"{text['run']['trials_finished']} of {text['run']['trials_planned']} trials "
        f"finished so far ({per[0]}-{per[-1]} a condition)"
    )


def _claim_6(x: _Summaries, v: dict) -> None:
    """The fields of claim 6 (the lower the density, the faster the oscillation)."""
    text = _text_claim(x, v, "6", ["c6_table", "c6_stats", "c6_parts"])
    if text is None:
        return
    c6 = text["claims"]["6"]
    dens = [d for d in DENSITIES if d in c6["front_frequency_hz"]]
    v["c6_table"] = "\n".join(
        [
            "| fluid (kg/m³) | " + " | ".join(dens) + " |",
            "|---|" + "---|" * len(dens),
            "| front joint's frequency, median [IQR] (Hz) | "
            + " | ".join(_miqr(c6["front_frequency_hz"][d], ".2f") for d in dens)
            + " |",
            "| trials | " + " | ".join(str(c6["front_frequency_hz"][d]["n"]) for d in dens) + " |",
        ]
    )
    v["c6_stats"] = (
        f"Spearman ρ = {c6['spearman_rho']:.3f}, p = {_g(c6['p'])}, n = {c6['n']}".replace(
            "= -", "= −"
        )
    )
    _text_verdict(text, v, "6")


def _claim_7(x: _Summaries, v: dict) -> None:
    """The fields of claim 7 (the mid-run elite against the final one)."""
    text = _text_claim(x, v, "7", ["c7_table", "c7_water_gap", "c7_parts"])
    if text is None:
        return
    seven = text["claims"]["7"]
    rows = [
        "| fluid | trials | generation | distance, mid-run → final, median (m) | mid-run less far "
        "/ farther / the same elite | Wilcoxon p | front frequency, mid-run → final (Hz) | "
        "mid-run faster / slower | Wilcoxon p |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for fluid in ("1.2", WATER):
        e = seven.get(fluid)
        if not e:
            continue
        d, f = e["distance"], e["frequency_hz"]
        rows.append(
            f"| {_label(f'rho{fluid}-j2')} | {e['n']} | {e['generation']} | "
            f"{d['mid']['median']:.4f} → {d['final']['median']:.4f} | "
            f"{_pct(d['share_mid_less'])} / {_pct(d['share_mid_greater'])} / "
            f"{_pct(d['share_equal'])} | {_g(d['p']) if 'p' in d else '–'} | "
            f"{f['mid']['median']:.2f} → {f['final']['median']:.2f} | "
            f"{_pct(f['share_mid_greater'])} / {_pct(f['share_mid_less'])} | "
            f"{_g(f['p']) if 'p' in f else '–'} |"
        )
    v["c7_table"] = "\n".join(rows)
    water = seven.get(WATER, {}).get("distance")
    v["c7_water_gap"] = (
        f"{1000 * (water['final']['median'] - water['mid']['median']):.1f} mm" if water else "–"
    )
    _text_verdict(text, v, "7")


def _claim_8(x: _Summaries, v: dict) -> None:
    """The fields of claim 8 (the 3-joint against the 5-joint fish)."""
    text = _text_claim(x, v, "8", ["c8_tests", "c8_n", "c8_table", "c8_parts"])
    if text is None:
        return
    c8 = text["claims"]["8"]
    t, sh = c8["tests"], c8["shapes"]
    fc = text["conditions"]
    v["c8_tests"] = "; ".join(
        f"{label}: 3 joints {t[k]['median_3']:{fmt}}, 5 joints {t[k]['median_5']:{fmt}} {unit}, "
        f"U = {t[k]['U']:.0f}, p = {_g(t[k]['p'])} (Holm {_g(t[k]['p_holm'])}), rank-biserial "
        f"{_signed(t[k]['rank_biserial'], '.2f')}"
        for k, label, fmt, unit in (
            ("amplitude_deg", "amplitude (mean over the joints)", ".1f", "°"),
            ("frequency_hz", "front joint's frequency", ".2f", "Hz"),
        )
    )
    v["c8_n"] = "/".join(str(fc[cell(WATER, n)]["trials"]) for n in (3, 5))
    rows = [
        "| fish | lag front → tail (s) | front to back | tail/front amplitude | tail larger | "
        "unbend/bend per joint, median (share > 1) |",
        "|---|---|---|---|---|---|",
    ]
    for n in ("3", "5"):
        z = sh[n]
        rows.append(
            f"| {n} joints | {_miqr(z['lag_s'])} | {_pct(z['share_front_to_back'])} | "
            f"{_miqr(z['amplitude_ratio'], '.2f')} | {_pct(z['share_tail_larger'])} | "
            + ", ".join(
                f"{u['median']:.2f} ({_pct(f)})"
                for u, f in zip(z["unbend_over_bend"], z["share_unbend_faster"])
            )
            + " |"
        )
    v["c8_table"] = "\n".join(rows)
    _text_verdict(text, v, "8")


def _text_claim(x: _Summaries, v: dict, claim: str, fields: list[str]) -> dict | None:
    """The summary of claims 6-8, or None (and `fields` saying so) while the conditions of
    `claim` have no finished trial."""
    text = x.s["text"]
    v["text_scale"] = _text_scale(text)
    if claim in text["claims"]:
        return text
    for name in fields:
        v[name] = "(no finished trials yet)"
    v[f"c{claim}_verdict"] = "not yet tested"
    return None


def _text_verdict(text: dict, v: dict, claim: str) -> None:
    parts = text_claim_parts(text)[claim]
    v[f"c{claim}_parts"] = _parts_text(parts)
    v[f"c{claim}_verdict"] = verdict([ok for _, ok in parts])


def _parts_text(parts: list[tuple[str, bool]]) -> str:
    return "; ".join(f"{name}: {'holds' if ok else 'does not hold'}" for name, ok in parts)


def _robust_row(summary: dict) -> tuple[dict, str]:
    """A robustness row's verdict per claim (with the failing parts) and its gaits cell."""
    cells = {}
    parts_of = claim_parts(summary) | text_claim_parts(summary)  # claims 1-5, then 6-8
    for claim in "12345678":
        if claim not in parts_of:
            cells[claim] = "–"
            continue
        parts = parts_of[claim]
        cell = verdict([ok for _, ok in parts])
        failing = [name for name, ok in parts if not ok]
        if failing and cell != "does not hold":
            cell += " (not: " + ", ".join(failing) + ")"
        cells[claim] = cell
    fc = summary["conditions"]
    beat = [
        c["distance"]["median"] > c["best_sine_gait"]["distance"]
        for c in fc.values()
        if "best_sine_gait" in c
    ]
    return cells, f"{sum(beat)} of {len(beat)}"


def _robust_scale(summary: dict) -> str:
    run = summary["run"]
    plan = run["plan"]
    scale = f"{plan['trials']} x {plan['generations']} x {plan['population']}"
    if run["trials_finished"] < run["trials_planned"]:
        scale += f", {run['trials_finished']} of {run['trials_planned']} trials"
    return scale


def _complete(summary: dict | None) -> bool:
    """A robustness variant's summary with every planned trial finished (None: not run yet)."""
    return (
        summary is not None
        and summary["run"]["trials_finished"] >= summary["run"]["trials_planned"]
    )


def _robustness(x: _Summaries, v: dict) -> None:
    """The robustness table: the five verdicts under every variant of the physics."""
    rob = x.s["robustness"]
    head = (
        "| variant | scale | claim 1 | claim 2 | claim 3 | claim 4 | claim 5 | claim 6 | claim 7 "
        "| claim 8 | evolved beats the best sine gait (conditions) |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|"
    )
    rows, default = [head], None
    complete: dict[str, tuple[str, dict, str]] = {}
    pending: list[str] = []
    for name, what in ROBUSTNESS:
        if name == "tau0.02":
            row = _shared_torque_row(x, rob)
            if row:
                rows.append(row[0])
                complete[name] = (what, row[1], "docs/replication/sensitivity-torque")
            else:
                pending.append(what)
            continue
        summary = rob[name]["summary"]
        if not _complete(summary):
            done = summary["run"]["trials_finished"] if summary else 0
            rows.append(
                f"| {what} (`make robustness-{name}`) | not yet complete ({done} trials) "
                "| | | | | | | | | |"
            )
            pending.append(what)
            continue
        cells, beat = _robust_row(summary)
        complete[name] = (what, cells, f"docs/replication/robustness/{name}")
        if name == "default":
            default = cells
        marked = [
            f"**{cells[k]}**"
            if default is not None and name != "default" and cells[k] != default[k]
            else cells[k]
            for k in "12345678"
        ]
        rows.append(
            f"| {what} (`make robustness-{name}`) | {_robust_scale(summary)} | "
            + " | ".join(marked)
            + f" | {beat} |"
        )
    v["robust_table"] = "\n".join(rows)
    v["robust_claims"] = _robust_claims(complete, pending)
    v["robust_limits"] = _robust_limits(rob)


#: The limit sweeps behind claims 1 and 2 (the issue's "limit sweeps"): the speed cap's values
#: and the control rate's, each a robustness variant (the default row is 12 rad/s and 60 Hz),
#: in this order, with grid.ROBUSTNESS's short labels.
ROBUST_LIMITS = tuple(
    (name, robustness_variant(name).short)
    for name in ("wmax6", "default", "wmax24", "wmax1000", "hz120")
)


def _robust_limits(rob: dict) -> str:
    """The limit sweeps side by side: per variant the median distance in air, at 200 kg/m^3 and
    in water (2 joints), the density effect's Spearman rho, the front joint's frequency in air
    and water, and the shares of trials with the larger tail and with the faster unbending per
    joint (claims 1, 2 and 3's measures)."""
    head = (
        "| the limit | air [m] | 200 kg/m³ [m] | water [m] | ρ(density, distance) | front "
        "joint's frequency, air / water [Hz] | tail larger (trials) | unbending faster, joint "
        "0 / 1 (trials) |\n|---|---|---|---|---|---|---|---|"
    )
    rows = [head]
    for name, what in ROBUST_LIMITS:
        summary = rob[name]["summary"]
        if not _complete(summary):
            done = summary["run"]["trials_finished"] if summary else 0
            rows.append(f"| {what} | not yet complete ({done} trials) | | | | | | |")
            continue
        c, claims = summary["conditions"], summary["claims"]
        air, thin, water = (c[cell(r, 2)] for r in ("1.2", "200", "998.2"))
        shares = claims["3"]["share_unbend_faster"]
        rows.append(
            f"| {what} | "
            + " | ".join(f"{x['distance']['median']:.3f}" for x in (air, thin, water))
            + f" | {claims['1']['spearman_rho']:.3f} | "
            f"{air['frequency_hz'][0]['median']:.2f} / {water['frequency_hz'][0]['median']:.2f} | "
            f"{claims['2']['share_tail_larger']:.0%} | "
            + " / ".join(f"{x:.0%}" for x in shares)
            + " |"
        )
    return "\n".join(rows)


#: The eight claims in a few words, and the figure that shows each (a variant's report has them).
ROBUST_CLAIMS = {
    "1": ("the lower the density, the farther", "fig09_position.png"),
    "2": ("periodic angles, a wave, the larger tail", "fig10_15_joint_angles.png"),
    "3": ("unbending faster than bending", "fig16_bend_unbend.png"),
    "4": ("fitness rises over the generations", "fig18_20_fitness.png"),
    "5": ("in water 3 joints farther than 2, 5 less far", "fig23_25_topology.png"),
    "6": ("the lower the density, the faster the oscillation", "fig10_15_joint_angles.png"),
    "7": ("the mid-run elite faster (air), less far (air, water)", "fig17_19_mid_run_elites.png"),
    "8": ("3 joints wide and slow, 5 narrow and fast, both waving", "fig23_25_topology.png"),
}


def _robust_claims(cells: dict, pending: list[str]) -> str:
    """Per claim, the complete variants that keep the default's verdict and those that change
    it (with the verdict and the figure that shows it), and the variants not yet complete.
    `cells`: {variant name: (its label, its verdicts per claim, its report folder)}, the
    default first."""
    if "default" not in cells:
        return "The default row is not complete yet: no variant can be compared with it."
    _, base, _ = cells["default"]
    lines = []
    for k, (words, fig) in ROBUST_CLAIMS.items():
        same = [
            label for name, (label, c, _) in cells.items() if name != "default" and c[k] == base[k]
        ]
        other = [
            f"{label}: {c[k]} ([figure]({folder}/{fig}))"
            for name, (label, c, folder) in cells.items()
            if name != "default" and c[k] != base[k]
        ]
        line = f"- **Claim {k}** ({words}), by default {base[k]}: "
        line += (
            f"the same under {len(same)} of {len(cells) - 1} complete variants"
            + (f" ({'; '.join(same)})" if same else "")
            if same
            else f"the same under none of the {len(cells) - 1} complete variants"
        )
        line += f"; changed under {'; '.join(other)}." if other else "; changed under none."
        lines.append(line)
    if pending:
        lines.append(f"- Not yet complete, so not counted: {'; '.join(pending)}.")
    return "\n".join(lines)


def _shared_torque_row(x: _Summaries, rob: dict) -> tuple[str, dict] | None:
    """The shared torque needs no run of its own for 2 joints (0.02 N m over 2 joints is the
    default 0.01 a joint, bit for bit): its 2-joint conditions are the default row's, its 3 and
    5 joints the sensitivity study's (10 trials of each), merged into one grid. The row and its
    verdicts per claim."""
    default = rob["default"]["summary"]
    if not _complete(default):
        return None
    torque = x.s["torque"]
    merged = {
        "conditions": {**default["conditions"], **torque["conditions"]},
        "claims": {
            **default["claims"],
            "4": {**default["claims"]["4"], **torque["claims"]["4"]},
            "5": torque["claims"]["5"],
        },
    }
    base, _ = _robust_row(default)
    cells, beat = _robust_row(merged)
    marked = [f"**{cells[k]}**" if cells[k] != base[k] else cells[k] for k in "12345678"]
    return (
        "| 0.02 N m shared by a fish's joints (2 joints: the default row's trials; 3 and 5: "
        "the sensitivity study) | 10 x 250 x 30 | " + " | ".join(marked) + f" | {beat} |"
    ), cells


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
