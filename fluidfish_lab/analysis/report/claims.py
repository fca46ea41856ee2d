"""The five claims of the paper's figures (1-5), the run and the engines: their fields of
REPLICATION.md."""

from __future__ import annotations

import numpy as np

from ...grid import cell
from ..paper_figures import joint_name
from .common import (
    ALPHA,
    DENSITIES,
    WATER,
    _direction,
    _engines_table,
    _g,
    _label,
    _list,
    _miqr,
    _order,
    _pct,
    _rise_after,
    _share_by,
    _Summaries,
    _tests_text,
    verdict,
)
from .prose import macro

#: The template of claims 1-5's tables and lists.
TEMPLATE = "claims.md.j2"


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
        (joint_name(j, len(c3["unbend_over_bend"])), u["median"] > 1 and sh > 0.5)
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


def _fields(v: dict, record: dict, *names: str) -> None:
    """Each field `names` of the report from its macro of claims.md.j2 over `record`."""
    for name in names:
        v[name] = macro(TEMPLATE, name, record)


def _the_run(x: _Summaries, v: dict) -> None:
    """The fields of the run: its scale, engine, progress, running time and rate."""
    run, plan, timing = x.run, x.plan, x.timing
    record = {
        "plan": plan,
        "reduced": x.rplan,
        "done": run["trials_finished"],
        "planned": run["trials_planned"],
        "conditions": len(x.fc),
        "per": sorted({c["trials"] for c in x.fc.values()}),
        "minutes": round(timing["running_s"] / 60),  # 3 h 59.6 min is 4 h 00 min
        "timing": timing,
        "projection": run["trials_planned"] / timing["trials_per_hour"],
    }
    v["full_engine"] = {"mujoco": "MuJoCo", "pybullet": "PyBullet"}[plan.get("engine", "pybullet")]
    v["reduced_plan"] = x.rplan
    _fields(
        v,
        record,
        "full_scale",
        "full_status",
        "full_status_long",
        "full_trials_per_condition",
        "full_running",
        "full_rate",
        "full_fish_steps",
        "full_stops",
        "full_projection",
        "full_goal_met",
        "reduced_scale",
    )


def _the_engines(x: _Summaries, v: dict) -> None:
    """The fields of the engines."""
    full, pyb, fc, rc, rplan = x.full, x.pyb, x.fc, x.rc, x.rplan
    v["engines_table"] = macro(TEMPLATE, "engines_table", _engines_table(full, pyb))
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
    v["c1_table_head"] = macro(TEMPLATE, "table_head", "fluid (kg/m³)", dens)
    v["c1_table_dist"] = macro(TEMPLATE, "c1_dist", [fc[cell(d, 2)]["distance"] for d in dens])
    v["c1_table_gait"] = macro(
        TEMPLATE, "c1_gait", [fc[cell(d, 2)]["best_sine_gait"] for d in dens]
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
    v["c1_gait_gain"] = macro(TEMPLATE, "c1_gait_gain", gains)
    v["c1_verdict"] = _claim_verdict(x, "1")
    v["c1_water_gait"] = macro(TEMPLATE, "c1_water_gait", water)
    v["c1_air_gait"] = macro(TEMPLATE, "c1_air_gait", air)


def _claim_2(x: _Summaries, v: dict) -> None:
    """The fields of claim 2."""
    full, red, air, water = x.full, x.red, x.air, x.water
    c2, r2 = full["claims"]["2"], red["claims"]["2"]
    v["c2_n"] = str(c2["lag_s"]["n"])
    v["c2_lag"] = f"{_miqr(c2['lag_s'])}"
    v["c2_ftb"] = _pct(c2["share_front_to_back"])
    v["c2_ratio"] = _miqr(c2["amplitude_ratio"], ".2f")
    v["c2_larger"] = _pct(c2["share_tail_larger"])
    v["c2_water"] = macro(TEMPLATE, "c2_water", water)
    v["c2_air"] = macro(TEMPLATE, "c2_air", air)
    tail_from = _claim_2_fluids(x, v)
    _claim_2_parts(x, v, tail_from)
    v["c2_verdict"] = _claim_verdict(x, "2")
    v["c2_reduced"] = macro(TEMPLATE, "c2_reduced", r2)
    _claim_2_five_joints(x, v)


def _claim_2_fluids(x: _Summaries, v: dict):
    """Claim 2 fluid by fluid: where the wave and the larger tail hold; the lowest density
    from which the tail is larger in every denser fluid (None: not even in water)."""
    fc, dens = x.fc, x.dens
    ratios = {d: fc[cell(d, 2)]["amplitude_ratio"]["median"] for d in dens}
    lags = {d: fc[cell(d, 2)]["lag_s"]["median"] for d in dens}
    tail_from = next((d for i, d in enumerate(dens) if all(ratios[e] > 1 for e in dens[i:])), None)
    v["c2_wave_fluids"] = macro(TEMPLATE, "c2_wave_fluids", {d: lags[d] for d in dens})
    v["c2_tail_fluids"] = macro(
        TEMPLATE, "c2_tail_fluids", [(d, ratios[d]) for d in dens], tail_from, dens[0]
    )
    return tail_from


def _claim_2_parts(x: _Summaries, v: dict, tail_from) -> None:
    """Claim 2's parts over the pooled trials: the wave, the larger tail, the periodicity."""
    fc, dens = x.fc, x.dens
    c2 = x.full["claims"]["2"]
    wave = c2["lag_s"]["median"] > 0 and c2["share_front_to_back"] > 0.5
    tail = (
        c2["amplitude_ratio"]["median"] > 1
        and c2["share_tail_larger"] > 0.5
        and tail_from == dens[0]
    )
    pooled_tail = c2["amplitude_ratio"]["median"] > 1 and c2["share_tail_larger"] > 0.5
    v["c2_parts"] = macro(TEMPLATE, "c2_parts", wave, tail, pooled_tail)
    freq = [fc[cell(d, 2)]["frequency_hz"][0] for d in dens]
    v["c2_periodic"] = macro(TEMPLATE, "c2_periodic", freq)


def _claim_2_five_joints(x: _Summaries, v: dict) -> None:
    """The 5-joint fish's wave between its end joints."""
    j5 = x.fc.get(cell(WATER, 5))
    v["c2_j5"] = macro(
        TEMPLATE,
        "c2_j5",
        j5["lag_s"] if j5 else None,
        _phase_head_to_tail(x, cell(WATER, 5)),
    )


def _phase_head_to_tail(x: _Summaries, name: str) -> bool:
    """Whether every adjacent joint pair of condition `name` has a positive circular mean phase
    (rules.json's wave, from head to tail); False without it."""
    pairs = ((x.s.get("rules") or {}).get("wave") or {}).get(name) or []
    means = [p["mean_deg"] for p in pairs if p["n"]]
    return bool(means) and all(m > 0 for m in means)


def _claim_3(x: _Summaries, v: dict) -> None:
    """The fields of claim 3."""
    full, red, fc, dens, water = x.full, x.red, x.fc, x.dens, x.water
    c3, r3 = full["claims"]["3"], red["claims"]["3"]
    k = len(c3["unbend_over_bend"])
    names = [joint_name(j, k) for j in range(k)]
    v["c3_joints"] = macro(
        TEMPLATE,
        "c3_joints",
        list(zip(names, c3["unbend_over_bend"], c3["share_unbend_faster"])),
    )
    exceptions = [
        (joint_name(j, k), d, u["median"])
        for d in dens
        for j, u in enumerate(fc[cell(d, 2)]["unbend_over_bend"])
        if u["median"] <= 1
    ]
    v["c3_exceptions"] = macro(TEMPLATE, "c3_exceptions", exceptions)
    v["c3_water"] = " / ".join(f"{u['median']:.2f}" for u in water["unbend_over_bend"])
    v["c3_reduced"] = macro(TEMPLATE, "c3_reduced", r3)
    v["c3_verdict"] = _claim_verdict(x, "3")


def _claim_4(x: _Summaries, v: dict) -> None:
    """The fields of claim 4."""
    full = x.full
    c4 = full["claims"]["4"]
    v["c4_curves"] = macro(
        TEMPLATE, "c4_curves", [(_label(n), c4[n]) for n in sorted(c4, key=_order)]
    )
    v["c4_rising"] = macro(TEMPLATE, "c4_rising", [c4[n]["share_rising"] for n in c4])
    v["c4_early"] = macro(TEMPLATE, "c4_early", [_share_by(full["curves"][n], 25) for n in c4])
    v["c4_verdict"] = _claim_verdict(x, "4")


def _claim_5(x: _Summaries, v: dict) -> None:
    """The fields of claim 5."""
    full, red, fc, d32, d25 = x.full, x.red, x.fc, x.d32, x.d25
    topo = {n: fc.get(cell(WATER, n)) for n in (2, 3, 5)}
    v["c5_table"] = macro(TEMPLATE, "c5_table", [topo[n]["distance"] for n in (2, 3, 5)])
    tests = {(t["a"], t["b"]): t for t in full["claims"]["5"]}
    v["c5_n"] = "/".join(str(topo[n]["trials"]) for n in (2, 3, 5))
    v["c5_tests"] = _tests_text(tests)
    v["c5_3v2"] = {1: "holds", 0: "is not significant", -1: "is reversed significantly"}[d32]
    v["c5_5v2"] = {
        1: "holds",
        0: "is not significant",
        -1: "does not hold, and the opposite holds significantly",
    }[d25]
    t = {n: np.array(topo[n]["per_trial"]["distance"]) for n in (2, 3, 5)}
    r5 = {(t["a"], t["b"]): t for t in red["claims"]["5"]}
    record = {
        "beats": {  # how many of a topology's trials beat every trial of another's
            (a, b): (int((t[a] > t[b].max()).sum()), int(t[a].size))
            for a, b in ((3, 2), (5, 2), (5, 3))
        },
        "ranges": {n: (float(t[n].min()), float(t[n].max())) for n in t},
        "reduced": r5.get((2, 5)),
    }
    _fields(
        v,
        record,
        "c5_3_beat",
        "c5_5_beat2",
        "c5_5_beat3",
        "c5_5_range",
        "c5_2_range",
        "c5_3_range",
        "c5_reduced",
    )
    v["c5_verdict"] = _claim_verdict(x, "5")


#: The sensitivity study's fields that claims.md.j2 writes.
TORQUE_FIELDS = ("t_budget", "t_scale", "t_j2_same")


def _torque_study(x: _Summaries, v: dict) -> None:
    """The fields of the sensitivity study: the torque per joint."""
    s, fc = x.s, x.fc
    tq = s["torque"]
    tplan, tc = tq["run"]["plan"], tq["conditions"]
    budget = tplan["total_torque"]
    a2, b2 = tc.get(cell(WATER, 2)), fc[cell(WATER, 2)]
    same = None
    if a2 is not None and budget / 2 == 0.01:  # its 2-joint trials are the grid's
        mine = dict(zip(a2["per_trial"]["trial"], a2["per_trial"]["distance"]))
        grid = dict(zip(b2["per_trial"]["trial"], b2["per_trial"]["distance"]))
        common = sorted(set(mine) & set(grid))
        same = (sum(mine[k] == grid[k] for k in common), len(common))
    _fields(v, {"budget": budget, "plan": tplan, "run": tq["run"], "same": same}, *TORQUE_FIELDS)
    v["t_table"] = _torque_table(x)
    _torque_tests(x, v)


def _torque_table(x: _Summaries) -> str:
    """The sensitivity study's table: per topology, the torque limit and the distances."""
    fc, tc = x.fc, x.s["torque"]["conditions"]
    budget = x.s["torque"]["run"]["plan"]["total_torque"]
    joints = [n for n in (2, 3, 5) if cell(WATER, n) in tc]
    return macro(
        TEMPLATE,
        "t_table",
        budget,
        joints,
        [tc[cell(WATER, n)]["distance"] for n in joints],
        [fc[cell(WATER, n)]["distance"] for n in joints],
        [tc[cell(WATER, n)]["best_sine_gait"] for n in joints],
    )


def _torque_tests(x: _Summaries, v: dict) -> None:
    """The sensitivity study's tests of claim 5, and whether either torque rule gives both
    halves."""
    d32, d25 = x.d32, x.d25
    ttests = {(t["a"], t["b"]): t for t in x.s["torque"]["claims"].get("5", [])}
    if ttests:
        t32, t25 = _direction(ttests, 3, 2), _direction(ttests, 2, 5)
        v["t_tests"] = _tests_text(ttests)
        v["t_3v2"] = {1: "holds", 0: "is not significant", -1: "is reversed significantly"}[t32]
        v["t_5v2"] = {1: "holds", 0: "is not significant", -1: "is reversed significantly"}[t25]
        v["t_verdict"] = verdict([t32 == 1, t25 == 1])
        # Neither rule gives both halves when each gives the half the other reverses.
        v["t_both"] = macro(TEMPLATE, "t_both", {(d32, d25), (t32, t25)} == {(1, -1), (-1, 1)})
    else:
        v["t_tests"], v["t_3v2"], v["t_5v2"], v["t_verdict"] = (
            "not yet computed",
            "–",
            "–",
            "not yet tested",
        )
        v["t_both"] = ""
