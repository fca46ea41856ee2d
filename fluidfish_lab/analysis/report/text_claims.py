"""The three claims of the paper's text (6-8): their fields of REPLICATION.md, computed here and
written by templates/text_claims.md.j2."""

from __future__ import annotations

from ...grid import cell
from .common import (
    ALPHA,
    DENSITIES,
    WATER,
    _label,
    _parts_text,
    _Summaries,
    verdict,
)
from .prose import macro

TEMPLATE = "text_claims.md.j2"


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
    v["c6_table"] = macro(TEMPLATE, "c6_table", dens, c6["front_frequency_hz"])
    v["c6_stats"] = macro(TEMPLATE, "c6_stats", c6)
    _text_verdict(text, v, "6")


def _claim_7(x: _Summaries, v: dict) -> None:
    """The fields of claim 7 (the mid-run elite against the final one)."""
    text = _text_claim(x, v, "7", ["c7_table", "c7_water_gap", "c7_parts"])
    if text is None:
        return
    seven = text["claims"]["7"]
    rows = [
        {"label": _label(cell(fluid)), "e": seven[fluid]}
        for fluid in ("1.2", WATER)
        if seven.get(fluid)
    ]
    v["c7_table"] = macro(TEMPLATE, "c7_table", rows)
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
    v["c8_tests"] = macro(
        TEMPLATE,
        "c8_tests",
        [
            ("amplitude (mean over the joints)", t["amplitude_deg"], ".1f", "°"),
            ("front joint's frequency", t["frequency_hz"], ".2f", "Hz"),
        ],
    )
    v["c8_n"] = "/".join(str(fc[cell(WATER, n)]["trials"]) for n in (3, 5))
    shapes = [
        (n, {**sh[n], "pairs": list(zip(sh[n]["unbend_over_bend"], sh[n]["share_unbend_faster"]))})
        for n in ("3", "5")
    ]
    v["c8_table"] = macro(TEMPLATE, "c8_table", shapes)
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
