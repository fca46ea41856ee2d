"""The paper beside the replication, the rules and the limit sweeps: the sections of
REPLICATION.md judged by RULES.md."""

from __future__ import annotations

from .common import WATER, _miqr, _Summaries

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
