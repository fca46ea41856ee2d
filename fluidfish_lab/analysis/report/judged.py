"""The paper beside the replication, the rules and the limit sweeps: the sections of
REPLICATION.md judged by RULES.md."""

from __future__ import annotations

from ...grid import ROBUSTNESS, cell
from .common import WATER, _Summaries
from .prose import render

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
    dist = {n: full.get(cell(WATER, n)) for n in (2, 3, 5)} | {"air": full.get(cell(1.2, 2))}
    numbers = {
        claim: render("paper_beside_numbers.md.j2", claim=claim, dist=dist, v=v)
        for claim, *_ in PAPER_SENTENCES
    }
    claims = (judged or {}).get("claims", {})
    variants = _under_the_variants(x.s.get("robustness") or {})
    rows = [
        {
            "claim": claim,
            "figure": fig,
            "says": says,
            "measure": measure,
            "numbers": numbers[claim],
            "older": v.get(f"c{claim}_verdict", "-"),
            "by_rules": claims.get(claim, {}).get("verdict", "not yet measured"),
            "variants": variants.get(claim, "not yet measured"),
        }
        for claim, fig, says, measure in PAPER_SENTENCES
    ]
    v["paper_beside"] = render("paper_beside.md.j2", rows=rows)


def _failing(claim: dict | None) -> set[tuple[str, str, str]]:
    """A judged claim's parts that do not hold: (part, condition, outcome)."""
    return {
        (p["part"], p["condition"], p["outcome"])
        for p in (claim or {}).get("parts", [])
        if p["outcome"] != "holds"
    }


def _under_the_variants(rob: dict) -> dict[str, str]:
    """Per claim, how its verdict by RULES.md under the default physics (the robustness
    study's default row, 10 trials a condition) fares under the other variants measured again:
    "the same under k of n", then each variant whose verdict differs, how many of the same
    verdict fail in other parts or conditions, and those not yet measured. Empty while the
    default row is not."""
    judged = {
        v.name: rob[v.name]["rules"]["claims"]
        for v in ROBUSTNESS
        if (rob.get(v.name) or {}).get("rules")
    }
    base = judged.pop("default", None)
    if base is None:
        return {}
    labels = {v.name: v.label for v in ROBUSTNESS}
    pending = [labels[v.name] for v in ROBUSTNESS if v.name != "default" and v.name not in judged]
    out = {}
    for claim, of_default in base.items():
        differ = [
            f"{c[claim]['verdict']} under {labels[name]}"
            for name, c in judged.items()
            if c.get(claim, {}).get("verdict") != of_default["verdict"]
        ]
        text = (
            f"{of_default['verdict']}: the same under {len(judged) - len(differ)} of {len(judged)}"
        )
        text += "".join(f"; {d}" for d in differ)
        moved = sum(
            1
            for c in judged.values()
            if c.get(claim, {}).get("verdict") == of_default["verdict"]
            and _failing(c.get(claim)) != _failing(of_default)
        )
        if moved:
            same = len(judged) - len(differ)
            text += (
                f"; {moved} of the {same} {'fails' if moved == 1 else 'fail'} in other parts or"
                " conditions (Robustness, below)"
            )
        if pending:
            text += f" (not yet measured: {', '.join(pending)})"
        out[claim] = text
    return out


def _by_the_rules(judged: dict | None, v: dict) -> None:
    """The claims' verdicts under docs/replication/RULES.md (analysis/verdicts.py's rules.json),
    beside the verdicts of the older rules above, and the Strouhal numbers and strides."""
    if not judged:
        v["rules_block"] = render("rules.md.j2", judged=None)
        return
    claims = [
        {
            "claim": claim,
            "verdict": judged["claims"][claim]["verdict"],
            "older": v.get(f"c{claim}_verdict", "-"),
            "failing": [
                f"{p['part']} ({p['condition']}: {p['outcome']})"
                for p in judged["claims"][claim]["parts"]
                if p["outcome"] != "holds"
            ],
        }
        for claim in sorted(judged["claims"], key=int)
    ]
    v["rules_block"] = render(
        "rules.md.j2",
        judged=judged,
        trials=", ".join(f"{k} {n}" for k, n in sorted(judged["trials"].items())),
        claims=claims,
        swimming=judged.get("swimming", {}),
        strouhal=_strouhal(judged.get("swimming", {})),
        wave=_wave(judged.get("wave", {})),
    )


def _strouhal(swimming: dict) -> dict | None:
    """Where the conditions' Strouhal numbers lie against the biological 0.2-0.4."""
    st = [m["strouhal"] for m in swimming.values() if m["strouhal"] == m["strouhal"]]
    if not st:
        return None
    low, high = min(st), max(st)
    where = (
        "above" if low > 0.4 else "below" if high < 0.2 else "within"
        if low >= 0.2 and high <= 0.4 else "partly outside"
    )  # fmt: skip
    return {"low": low, "high": high, "where": where}


def _wave(wave: dict) -> dict | None:
    """The wave-as-phase table: its joint pairs (the widest fish's) and a row a condition, its
    cells padded to them, and the direction of its mean wave."""
    if not wave:
        return None
    width = max(len(pairs) for pairs in wave.values())
    rows = []
    for name, pairs in wave.items():
        means = [p["mean_deg"] for p in pairs if p["n"]]
        direction = (
            "head to tail" if means and all(m > 0 for m in means)
            else "tail to head" if means and all(m < 0 for m in means)
            else "mixed"
        )  # fmt: skip
        rows.append({"name": name, "cells": pairs + [{"n": 0}] * (width - len(pairs)),
                     "direction": direction})  # fmt: skip
    return {"pairs": [f"{k + 1}-{k + 2}" for k in range(width)], "rows": rows}


def _controls(controls: dict | None, sine: list | None, v: dict) -> None:
    """The controls of RULES.md section 6 (analysis/control_runs.py's controls.json, and the
    sine grid's CSV): random search against the RCGA, the literal setting with its drift in
    vacuum and its claims by the same rules, the sine baseline's optimum."""
    claims = [
        {"claim": k, "verdict": c["verdict"]}
        for k, c in sorted(
            ((controls or {}).get("literal_claims") or {}).items(), key=lambda kc: int(kc[0])
        )
    ]
    reading = None
    if controls and controls.get("random"):
        gains = {
            rho: r["rcga"]["median"] / r["random"]["median"] - 1
            for rho, r in controls["random"].items()
            if r["random"]["median"] > 0
        }
        literal = controls.get("literal") or {}
        reading = {
            "gains": gains,
            "moved_mm": [1000 * r["distance"]["median"] for r in literal.values()],
            "drift_mm": [1000 * r["vacuum"]["median"] for r in literal.values()],
            "braked": bool(literal)
            and all(r["distance"]["median"] < r["vacuum"]["median"] for r in literal.values()),
        }
    v["controls_block"] = render(
        "controls.md.j2", controls=controls, literal_claims=claims, sine=sine, reading=reading
    )


def _limits(judged: dict | None, v: dict) -> None:
    """The actuator-limit sweeps (analysis/limits.py's limits.json): claim 1 per row, claims
    2-3 per cell, counted; and what the density claim becomes."""
    if not judged:
        v["limits_block"] = render("limits.md.j2", judged=None)
        return
    rows = []
    for r in judged["rows"]:
        key = (r["joint_torque"], r["max_joint_speed"])
        cells = [c for c in judged["cells"] if (c["joint_torque"], c["max_joint_speed"]) == key]
        air = next((c for c in cells if c["fluid_density"] == 1.2), None)
        water = next((c for c in cells if c["fluid_density"] == 998.2), None)
        n = sorted({c["trials"] for c in cells})
        rows.append(
            {
                "torque": r["joint_torque"],
                "cap": r["max_joint_speed"],
                "trials": "-".join(str(k) for k in (n[0], n[-1]) if k) if len(n) > 1 else n[0],
                "claim1": r["claim1"],
                "claim2": sum(c["claim2"] == "holds" for c in cells),
                "claim3": sum(c["claim3"] == "holds" for c in cells),
                "cells": len(cells),
                "air": air["distance"]["median"] if air else float("nan"),
                "water": water["distance"]["median"] if water else float("nan"),
            }
        )
    v["limits_block"] = render(
        "limits.md.j2", judged=judged, rows=rows, density=_density_claim(judged)
    )


def _density_claim(judged: dict) -> dict | None:
    """What the paper's density claim becomes at the default speed cap: the torques where
    claim 1 holds and those where it does not, each with the dimensionless torque Pi of its
    water and air fish (None without a row at the default cap)."""
    rows = [r for r in judged["rows"] if r["max_joint_speed"] == 12.0]
    if not rows:
        return None
    pi = {
        (c["joint_torque"], c["fluid_density"]): c["pi"]
        for c in judged["cells"]
        if c["max_joint_speed"] == 12.0
    }

    def torques(rs):
        return [
            {
                "torque": r["joint_torque"],
                "pi_water": pi.get((r["joint_torque"], 998.2), float("nan")),
                "pi_air": pi.get((r["joint_torque"], 1.2), float("nan")),
            }
            for r in rs
        ]

    return {
        "held": torques([r for r in rows if r["claim1"] == "holds"]),
        "not_held": torques([r for r in rows if r["claim1"] != "holds"]),
    }
