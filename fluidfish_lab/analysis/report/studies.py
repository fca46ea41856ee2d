"""The studies beside the claims: the field's optimisers, the baselines and controls, the
robustness table."""

from __future__ import annotations

from ...grid import ROBUSTNESS_SCALE, cell, robustness_variant
from .claims import claim_parts
from .common import ALPHA, ROBUSTNESS, WATER, _complete, _Summaries, verdict
from .prose import macro
from .text_claims import text_claim_parts

#: The template of the studies' tables.
TEMPLATE = "studies.md.j2"


def _optimisers(x: "_Summaries", v: dict) -> None:
    """The optimisers on the paper's task: the table and its reading (`make optimisers`)."""
    summary, plan = x.s["optimisers"]["summary"], x.s["optimisers"]["plan"]
    from ..replication import OPTIMISER_LABELS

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
    v["opt_table"] = _optimiser_table(x, rows)
    v["opt_reading"] = _optimiser_reading(rows, plan)


def _optimiser_table(x: "_Summaries", rows: dict) -> str:
    """The optimisers' table, a row each in the file's order."""
    walls = (x.s["optimisers"]["timing"] or {}).get("wall_s_per_condition", {})
    return macro(
        TEMPLATE,
        "opt_table",
        [
            (r, walls.get(cell(WATER, 2) if a == "rcga" else cell(WATER, 2, algorithm=a)))
            for a, r in rows.items()
        ],
    )


def _optimiser_reading(rows: dict, plan: dict) -> str:
    """What the optimisers' table says, in sentences: how far each got, which differ
    significantly from the RCGA (Holm), how far the trials are, and why PPO's fish swims so
    little when it does."""
    from math import comb

    significant = [a for a in rows if "p_holm" in rows[a] and rows[a]["p_holm"] < ALPHA]
    counts = {a: r["trials"] for a, r in rows.items()}
    partial = None
    if min(counts.values()) < plan["trials"]:
        n_ref = counts.get("rcga", 0)
        floor = min(
            (2 / comb(n + n_ref, n) for a, n in counts.items() if a != "rcga" and n and n_ref),
            default=1.0,
        )
        partial = {
            "so_far": [(rows[a]["label"].split(" (")[0], n) for a, n in counts.items()],
            "planned": plan["trials"],
            "floor": floor,
            "tests": sum(1 for a in counts if a != "rcga"),  # Holm: the smallest p times these
        }
    ppo, ref = rows.get("ppo"), rows.get("rcga")
    return macro(
        TEMPLATE,
        "opt_reading",
        {
            "partial": partial,
            "ppo_still": bool(
                ppo and ref and ppo["distance"]["median"] < 0.1 * ref["distance"]["median"]
            ),
            "ppo": ppo,
            "rcga": ref,
            "ranked": [
                rows[a]["label"]
                for a in sorted(rows, key=lambda a: -rows[a]["distance"]["median"])
            ],
            "better": [rows[a]["label"] for a in significant if rows[a]["rank_biserial"] > 0],
            "worse": [rows[a]["label"] for a in significant if rows[a]["rank_biserial"] < 0],
        },
    )


def _baselines(x: _Summaries, v: dict) -> None:
    """The fields of baselines (the reduced run): CMA-ES against the RCGA, the paper's literal
    drag law, and the evolved fish against the best sine gait of the sweep."""
    rc, rplan = x.rc, x.rplan
    rga = rc[cell(WATER, 2)]
    scored = {n: c for n, c in rc.items() if "best_sine_gait" in c and not n.endswith("-paper")}
    record = {
        "rcga": rga,
        "cmaes": rc.get(cell(WATER, 2, algorithm="cmaes")),
        "paper": rc.get(cell(WATER, 2, drag_model="paper")),
        "gaits": len(rga["best_sine_gait"]["sweep"]),
        "scored": len(scored),
        "wins": sum(
            c["distance"]["median"] > c["best_sine_gait"]["distance"] for c in scored.values()
        ),
        "j3": rc.get(cell(WATER, 3)),
        "j5": rc.get(cell(WATER, 5)),
    }
    v["b_budget"] = f"{rplan['generations']} x {rplan['population']}"
    for field in ("b_cmaes", "b_paper", "b_gaits"):
        v[field] = macro(TEMPLATE, field, record)


def _robust_row(summary: dict) -> tuple[dict, str]:
    """A robustness row's verdict per claim (with the failing parts) and its gaits cell."""
    cells = {}
    parts_of = claim_parts(summary) | text_claim_parts(summary)  # claims 1-5, then 6-8
    for claim in "12345678":
        if claim not in parts_of:
            cells[claim] = "–"
            continue
        parts = parts_of[claim]
        cells[claim] = macro(
            TEMPLATE,
            "verdict_cell",
            verdict([ok for _, ok in parts]),
            [name for name, ok in parts if not ok],
        )
    fc = summary["conditions"]
    beat = [
        c["distance"]["median"] > c["best_sine_gait"]["distance"]
        for c in fc.values()
        if "best_sine_gait" in c
    ]
    return cells, macro(TEMPLATE, "of", sum(beat), len(beat))


def _robustness(x: _Summaries, v: dict) -> None:
    """The robustness table by the older rules: the eight verdicts under every variant of the
    physics, each marked where it differs from the default row's; then claim by claim, the
    limit sweeps side by side, and the same by RULES.md."""
    rob = x.s["robustness"]
    rows, default = [], None
    complete: dict[str, tuple[str, dict, str]] = {}
    pending: list[str] = []
    for name, what in ROBUSTNESS:
        if name == "tau0.02":
            row = _shared_torque_row(x, rob)
            if row:
                rows.append(row[0])
                complete[name] = (what, row[1], FIGURES[name])
            else:
                pending.append(what)
            continue
        summary = rob[name]["summary"]
        made = f"make robustness-{name}"
        if not _complete(summary):
            done = summary["run"]["trials_finished"] if summary else 0
            rows.append({"what": what, "made": made, "done": done})
            pending.append(what)
            continue
        cells, beat = _robust_row(summary)
        complete[name] = (what, cells, f"docs/replication/robustness/{name}")
        if name == "default":
            default = cells
        marked = [
            (cells[k], default is not None and name != "default" and cells[k] != default[k])
            for k in "12345678"
        ]
        plan, run = summary["run"]["plan"], summary["run"]
        scale = {
            "plan": plan,
            "finished": run["trials_finished"],
            "planned": run["trials_planned"],
        }
        rows.append({"what": what, "made": made, "scale": scale, "cells": marked, "beat": beat})
    v["robust_table"] = macro(TEMPLATE, "robust_table", rows)
    v["robust_claims"] = _robust_claims(complete, pending)
    v["robust_limits"] = _robust_limits(rob)
    _robust_rules(rob, v)


#: Where a robustness row's figures are when not beside its rules.json: the shared torque's
#: 3 and 5 joints are the sensitivity study's.
FIGURES = {"tau0.02": "docs/replication/sensitivity-torque"}


def _rules_cell(claim: dict | None) -> str:
    """A claim's verdict by RULES.md in a table cell: the verdict, the parts that do not hold
    (each with its conditions and outcome), and claim 4's scope in a variant."""
    if claim is None:
        return "–"
    failing: dict[tuple[str, str], list[str]] = {}
    for p in claim["parts"]:
        if p["outcome"] != "holds":
            failing.setdefault((p["part"], p["outcome"]), []).append(p["condition"])
    return macro(TEMPLATE, "rules_cell", claim["verdict"], failing, "scope" in claim)


def _robust_rules(rob: dict, v: dict) -> None:
    """The robustness table by RULES.md: per variant measured again from its trials' genomes
    (docs/replication/robustness/NAME/rules.json), its eight verdicts, their change against the
    default row's, and where its fish swim (the Strouhal number and stride, water, 2 joints,
    and the Strouhal numbers' range over the grid's conditions); then claim by claim."""
    base = (rob["default"].get("rules") or {}).get("claims")
    base_cells = {k: _rules_cell(base.get(k)) for k in "12345678"} if base else None
    rows, judged, pending = [], {}, []

    def changed(name: str, claim: str, text: str) -> bool:
        return base_cells is not None and name != "default" and text != base_cells[claim]

    for name, what in ROBUSTNESS:
        rules = rob.get(name, {}).get("rules")
        if rules is None:
            made = robustness_variant(name).made_by or f"make robustness-{name}"
            rows.append({"what": what, "made": made, "judged": False})
            pending.append(what)
            continue
        cells = {k: _rules_cell(rules["claims"].get(k)) for k in "12345678"}
        water = rules["swimming"].get(cell("998.2", 2), {})
        st = [m["strouhal"] for m in rules["swimming"].values() if m["strouhal"] == m["strouhal"]]
        rows.append(
            {
                "what": what,
                "made": f"make robustness-rules-{name}",
                "folder": f"docs/replication/robustness/{name}",
                "judged": True,
                "trials": sum(rules["trials"].values()),
                "cells": [(cells[k], changed(name, k, cells[k])) for k in "12345678"],
                "st_water": water.get("strouhal"),
                "stride_water": water.get("stride_body_lengths"),
                "st_range": (min(st), max(st)) if st else None,
            }
        )
        judged[name] = (what, cells, FIGURES.get(name, rows[-1]["folder"]))
    v["robust_rules_table"] = macro(TEMPLATE, "robust_rules", rows)
    v["robust_rules_claims"] = _robust_claims(judged, pending, "measured again")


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
    rows = []
    for name, what in ROBUST_LIMITS:
        summary = rob[name]["summary"]
        if not _complete(summary):
            rows.append((what, {"done": summary["run"]["trials_finished"] if summary else 0}))
            continue
        c, claims = summary["conditions"], summary["claims"]
        air, thin, water = (c[cell(r, 2)] for r in ("1.2", "200", "998.2"))
        rows.append(
            (
                what,
                {
                    "done": None,
                    "air": air,
                    "thin": thin,
                    "water": water,
                    "rho": claims["1"]["spearman_rho"],
                    "tail": claims["2"]["share_tail_larger"],
                    "shares": claims["3"]["share_unbend_faster"],
                },
            )
        )
    return macro(TEMPLATE, "robust_limits", rows)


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


def _robust_claims(cells: dict, pending: list[str], done: str = "complete") -> str:
    """Per claim, the variants that keep the default's verdict and those that change it (with
    the verdict and the figure that shows it), and the variants not yet counted. `cells`:
    {variant name: (its label, its verdicts per claim, its report folder)}, the default
    first; `done`: what a counted variant is ("complete", "measured again")."""
    if "default" not in cells:
        return macro(TEMPLATE, "robust_claims", None, [], pending, done)
    _, base, _ = cells["default"]
    others = [
        (label, c, folder) for name, (label, c, folder) in cells.items() if name != "default"
    ]
    claims = [
        {
            "claim": k,
            "words": words,
            "base": base[k],
            "same": [label for label, c, _ in others if c[k] == base[k]],
            "other": [
                (label, c[k], f"{folder}/{fig}") for label, c, folder in others if c[k] != base[k]
            ],
        }
        for k, (words, fig) in ROBUST_CLAIMS.items()
    ]
    return macro(TEMPLATE, "robust_claims", claims, others, pending, done)


#: The shared torque's row: its 2-joint trials are the default row's.
SHARED_TORQUE_ROW = (
    "0.02 N m shared by a fish's joints (2 joints: the default row's trials; 3 and 5: the "
    "sensitivity study)"
)


def _shared_torque_row(x: _Summaries, rob: dict) -> tuple[dict, dict] | None:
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
    return {
        "what": SHARED_TORQUE_ROW,
        "made": None,
        "scale": {"plan": ROBUSTNESS_SCALE, "finished": 0, "planned": 0},
        "cells": [(cells[k], cells[k] != base[k]) for k in "12345678"],
        "beat": beat,
    }, cells
