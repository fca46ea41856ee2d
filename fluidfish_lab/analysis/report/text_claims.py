"""The three claims of the paper's text (6-8): their fields of REPLICATION.md."""

from __future__ import annotations

from ...grid import cell
from .common import (
    ALPHA,
    DENSITIES,
    WATER,
    _g,
    _label,
    _miqr,
    _parts_text,
    _pct,
    _signed,
    _Summaries,
    verdict,
)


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
