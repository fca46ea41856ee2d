"""The actuator-limit sweeps (`fluidfish experiment limits`): claims 1-3 judged per cell by
docs/replication/RULES.md, a phase diagram of the verdicts, and the distances against the
dimensionless group of the actuator's torque and the fluid's load.

Why that group: with the body as dense as the fluid (the paper's setting), mass, drag, buoyancy
and weight all scale with rho, and the servo commands speeds; so the motion depends on the torque
limit only through tau / rho (tests/test_fluid_physics.py checks the exact scaling). Made
dimensionless with the plate's size and the speed cap omega_max, the load a joint drives is the
pressure drag torque of a box face swung at the cap, rho C_D S l^3 omega_max^2 (S = l W the
face, l the box length; the plate's inertial torque I omega_max^2 differs from it by the body's
fixed proportions only), and

    Pi = tau / (rho C_D S l^3 omega_ref^2),   omega_ref = 12 rad/s (the default cap).

The reference speed is fixed, not each cell's cap: where the torque binds, the cap does not
act, and the sweeps show every cap's fish on one curve of Pi; where the torque does not bind,
the cap (and, above about 24 rad/s, the servo and the 60 Hz controller) sets a plateau of its
own. Pi ~ 1 is the torque that swings a plate at the reference speed against its drag.

Each trial's gait measures (RULES section 4) come from its best genome swum again for one
episode (`trial_measures`, cached beside it as rules_measures.json)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from fluidfish.files import atomic_json

from . import rules

__all__ = ["load_cells", "judge_cells", "write_limits", "pi_group", "trial_measures"]

MEASURES = "rules_measures.json"
CAP_DEFAULT = 12.0


#: rad/s, the reference speed of Pi (the simulator's default speed cap).
OMEGA_REF = 12.0


def pi_group(tau: float, rho: float, joints: int = 2) -> float:
    """The dimensionless torque of the module docstring, for the default fish's boxes."""
    from fluid_sim_node.config import SimConfig

    c = SimConfig()
    box = c.body_length / (joints + 1)
    return tau / (rho * c.drag_coefficient * box * c.body_width * box**3 * OMEGA_REF**2)


def trial_measures(folder: Path, result: dict) -> dict:
    """RULES' gait measures of a finished trial's best fish (cached in the trial folder)."""
    cache = Path(folder) / MEASURES
    if cache.is_file():
        kept = json.loads(cache.read_text())
        if "strouhal" in kept:
            return kept
    from controller_node import Network, load_genome_file
    from evolution_node.evaluator import run_episode
    from fluid_sim_node import SimConfig, open_world

    from ..grid import Condition
    from .wave import gait_measures, swimming_numbers

    cond = Condition(**result["condition"])
    sim = SimConfig(**cond.physics(), batch_size=1)
    _, genome = load_genome_file(Path(folder) / "best_genome.json")
    with open_world(sim) as w:
        out = run_episode(
            w, Network(sim.joints, genome[None], sim.target_limit_deg), cond.steps, record=True
        )
    tr = out.trajectory
    m = gait_measures(tr.theta[:, 0], sim.time_step)
    m["distance"] = float(out.distance[0])
    m |= swimming_numbers(
        tr.x[:, 0], tail_edge_z(tr, sim), m["f0_hz"][-1], sim.time_step, sim.body_length
    )
    atomic_json(cache, m)
    return m


def tail_edge_z(trajectory, sim) -> np.ndarray:
    """(T,) m: the height of fish 0's trailing edge, the tail box's rear face centre (its COM
    less half a box length along its own axis; the head points to +x)."""
    from fluid_sim_node.fluid import quat_to_matrix

    pos = trajectory.body_positions[:, 0, -1]
    R = quat_to_matrix(trajectory.body_orientations[:, 0, -1])
    half = sim.box_size[0] / 2
    return pos[:, 2] - half * R[:, 2, 0]


def load_cells(out: Path) -> dict:
    """{(torque, cap, density): [trial rows]} of a limits experiment folder; each row the
    result.json's numbers with RULES' measures beside them."""
    cells: dict = {}
    for path in sorted(Path(out).glob("*/trial-*/result.json")):
        r = json.loads(path.read_text())
        c = r["condition"]
        if c.get("joint_torque") is None:
            continue
        if (
            not (path.parent / MEASURES).is_file()
            and not (path.parent / "best_genome.json").is_file()
        ):
            continue  # a kept trial of before its genome was kept: no gait to measure
        m = trial_measures(path.parent, r)
        cap = CAP_DEFAULT if c.get("max_joint_speed") is None else c["max_joint_speed"]
        row = {
            "trial": r["trial"],
            "distance": r["distance"],
            "unbend_over_bend": r["unbend_over_bend"],
            **m,
        }
        cells.setdefault((c["joint_torque"], cap, c["fluid_density"]), []).append(row)
    return cells


def _row_tests(rows: dict) -> dict:
    """Claims 1-3 over one row of the sweep (one torque and cap; its densities), Holm over each
    claim's tests: {"1": (outcome, test), "2": {rho: outcomes}, "3": {rho: outcomes}}."""
    densities = sorted(rows)
    # Claim 1: the distance falls with density (trend), the lowest's median beyond 1 % of the
    # highest's.
    x = [rho for rho in densities for _ in rows[rho]]
    y = [t["distance"] for rho in densities for t in rows[rho]]
    lo = float(np.median([t["distance"] for t in rows[densities[0]]]))
    hi = float(np.median([t["distance"] for t in rows[densities[-1]]]))
    c1 = rules.trend("1", x, y, 0.01 * abs(hi), -1, lo - hi) if len(densities) > 1 else None
    out = {"1": (rules.judge([c1])[0] if c1 else "none", c1)}
    for claim, make in (("2", _claim2_tests), ("3", _claim3_tests)):
        tests = [(rho, t) for rho in densities for t in make(rows[rho])]
        outcomes = rules.judge([t for _, t in tests])
        per: dict = {}
        for (rho, t), o in zip(tests, outcomes):
            per.setdefault(rho, []).append((t.what, o))
        out[claim] = per
    return out


def _claim2_tests(trials: list) -> list:
    amp = [t["amplitude_5_95_deg"] for t in trials]
    return [
        rules.sign_test("2a", [t["periodicity"] for t in trials], 0.5, 0.0),
        rules.sign_test("2b", [float(np.nanmean(t["phase_lag_deg"])) for t in trials], 0.0, 1.0),
        rules.sign_test("2c", [a[-1] - a[0] for a in amp], 0.0, 1.0),
    ]


def _claim3_tests(trials: list) -> list:
    n = len(trials[0]["unbend_over_bend"])
    return [
        rules.sign_test(f"3 joint {j + 1}", [t["unbend_over_bend"][j] for t in trials], 1.0, 0.02)
        for j in range(n)
    ]


def judge_cells(cells: dict) -> dict:
    """Every cell's numbers and verdicts: {"cells": [...], "rows": [...]} (JSON-ready)."""
    rows: dict = {}
    for (tau, cap, rho), trials in cells.items():
        rows.setdefault((tau, cap), {})[rho] = trials
    out_cells, out_rows = [], []
    for (tau, cap), row in sorted(rows.items()):
        judged = _row_tests(row)
        c1, t1 = judged["1"]
        out_rows.append(
            {
                "joint_torque": tau,
                "max_joint_speed": cap,
                "densities": sorted(row),
                "claim1": rules.verdict([c1]),
                "claim1_detail": t1.detail if t1 else "one density",
            }
        )
        for rho, trials in sorted(row.items()):
            d = [t["distance"] for t in trials]
            q1, med, q3 = np.percentile(d, [25, 50, 75])
            c2 = judged["2"][rho]
            c3 = judged["3"][rho]
            out_cells.append(
                {
                    "joint_torque": tau,
                    "max_joint_speed": cap,
                    "fluid_density": rho,
                    "trials": len(trials),
                    "distance": {"median": med, "q1": q1, "q3": q3},
                    "pi": pi_group(tau, rho),
                    "f0_hz": float(np.median([t["f0_hz"][0] for t in trials])),
                    **swimming_medians(trials),
                    "phase_lag_deg": _circ(
                        [float(np.nanmean(t["phase_lag_deg"])) for t in trials]
                    ),
                    "claim2": rules.verdict([o for _, o in c2]),
                    "claim2_parts": dict(c2),
                    "claim3": rules.verdict([o for _, o in c3]),
                    "claim3_parts": dict(c3),
                    "per_trial_distance": d,
                }
            )
    return {"cells": out_cells, "rows": out_rows}


def swimming_medians(trials: list) -> dict:
    """The median Strouhal number and stride of a condition's trials (NaN-free medians)."""
    out = {}
    for key in ("strouhal", "stride_body_lengths"):
        x = [t[key] for t in trials if not math.isnan(t.get(key, math.nan))]
        out[key] = float(np.median(x)) if x else math.nan
    return out


def _circ(deg: list) -> dict:
    """Circular mean and standard deviation, degrees (scipy.stats.circmean / circstd)."""
    from scipy import stats

    x = np.radians([v for v in deg if not math.isnan(v)])
    if x.size == 0:
        return {"mean": math.nan, "sd": math.nan}
    mean = math.degrees(stats.circmean(x, high=math.pi, low=-math.pi))
    return {"mean": mean, "sd": math.degrees(stats.circstd(x, high=math.pi, low=-math.pi))}


VERDICT_COLOURS = {
    "holds": "#2e7d32",
    "partly holds": "#f9a825",
    "does not hold": "#9e9e9e",
    "contradicted": "#c62828",
}


def verdict_legend(fig) -> None:
    """The verdicts' colours as a legend under figure `fig` (every figure of verdicts)."""
    from matplotlib.patches import Patch

    fig.legend(
        handles=[Patch(color=c, label=v) for v, c in VERDICT_COLOURS.items()],
        loc="lower center",
        ncol=4,
        fontsize=8,
    )


def _figures(judged: dict, dest: Path) -> list[Path]:
    """The phase diagrams of the verdicts (torque x density; speed cap x torque) and the
    collapse on Pi."""
    import matplotlib

    matplotlib.use("Agg")
    return _phase_diagrams(judged, dest) + [_collapse(judged["cells"], dest)]


def _phase_diagrams(judged: dict, dest: Path) -> list[Path]:
    """Claims 1-3's verdict in every cell, the cell's median distance written in it."""
    import matplotlib.pyplot as plt

    made = []
    cells = judged["cells"]
    for name, cap_rows, title in (
        ("fig_limits_torque.png", lambda c: c["max_joint_speed"] == CAP_DEFAULT, "torque"),
        ("fig_limits_cap.png", lambda c: c["max_joint_speed"] != CAP_DEFAULT, "cap"),
    ):
        sel = [c for c in cells if cap_rows(c)]
        if not sel:
            continue
        rows = sorted({(c["joint_torque"], c["max_joint_speed"]) for c in sel})
        cols = sorted({c["fluid_density"] for c in sel})
        fig, axes = plt.subplots(1, 3, figsize=(15, 1.2 + 0.55 * len(rows)), sharey=True)
        for ax, key in zip(axes, ("claim1", "claim2", "claim3")):
            _claim_axis(ax, key, rows, cols, sel, judged)
        axes[0].set_yticks(
            np.arange(len(rows)) + 0.5,
            [f"tau {t:g} N m" + (f", cap {w:g}" if title == "cap" else "") for t, w in rows],
        )
        verdict_legend(fig)
        fig.suptitle(
            "Verdicts per cell (RULES.md), median distance of the 10 trials; 2 joints, 250 x 30"
            + (", speed cap 12 rad/s" if title == "torque" else ""),
            fontsize=10,
        )
        fig.tight_layout(rect=(0, 0.08, 1, 0.95))
        fig.savefig(dest / name, dpi=110)
        plt.close(fig)
        made.append(dest / name)
    return made


def _claim_axis(ax, key: str, rows: list, cols: list, sel: list, judged: dict) -> None:
    """One claim's verdicts over the cells `sel` (rows: (torque, cap); cols: densities)."""
    import matplotlib.pyplot as plt

    for i, (tau, cap) in enumerate(rows):
        for j, rho in enumerate(cols):
            cell = next(
                (
                    c
                    for c in sel
                    if (c["joint_torque"], c["max_joint_speed"], c["fluid_density"])
                    == (tau, cap, rho)
                ),
                None,
            )
            if cell is None:
                continue
            v = _cell_verdict(judged, cell, key, tau, cap)
            ax.add_patch(plt.Rectangle((j, i), 1, 1, color=VERDICT_COLOURS[v], ec="white"))
            ax.text(
                j + 0.5,
                i + 0.5,
                f"{cell['distance']['median']:.2f} m",
                ha="center",
                va="center",
                fontsize=7,
                color="white",
            )
    ax.set_xlim(0, len(cols))
    ax.set_ylim(0, len(rows))
    ax.set_xticks(np.arange(len(cols)) + 0.5, [f"{r:g}" for r in cols])
    ax.set_xlabel("fluid density, kg/m^3")
    ax.set_title(
        {
            "claim1": "claim 1: farther in less dense fluid (per row)",
            "claim2": "claim 2: periodic, head-to-tail wave, larger tail",
            "claim3": "claim 3: unbending faster on each joint",
        }[key],
        fontsize=9,
    )


def _cell_verdict(judged: dict, cell: dict, key: str, tau: float, cap: float) -> str:
    """A cell's verdict of claim `key`; claim 1's is its row's (judged across the densities)."""
    if key != "claim1":
        return cell[key]
    return next(
        r["claim1"]
        for r in judged["rows"]
        if (r["joint_torque"], r["max_joint_speed"]) == (tau, cap)
    )


def _collapse(cells: list, dest: Path) -> Path:
    """Every trial's distance against the dimensionless torque Pi."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    caps = sorted({c["max_joint_speed"] for c in cells})
    markers = dict(zip(caps, "osD^v"))
    cmap = plt.get_cmap("viridis")
    rhos = sorted({c["fluid_density"] for c in cells})
    for c in cells:
        colour = cmap(rhos.index(c["fluid_density"]) / max(1, len(rhos) - 1))
        ax.scatter(
            [c["pi"]] * len(c["per_trial_distance"]),
            c["per_trial_distance"],
            s=10,
            marker=markers[c["max_joint_speed"]],
            color=colour,
            alpha=0.7,
        )
    ax.set_xscale("log")
    ax.set_xlabel("Pi = tau / (rho C_D S l^3 omega_ref^2), omega_ref = 12 rad/s")
    ax.set_ylabel("distance after 5 s, m")
    for rho in rhos:
        ax.scatter([], [], color=cmap(rhos.index(rho) / max(1, len(rhos) - 1)), label=f"{rho:g}")
    for w in caps:
        ax.scatter([], [], color="k", marker=markers[w], label=f"cap {w:g} rad/s")
    ax.legend(fontsize=7, ncol=2, title="density kg/m^3 / speed cap", title_fontsize=7)
    ax.set_title("Every trial of the limit sweeps against the dimensionless torque", fontsize=10)
    fig.tight_layout()
    fig.savefig(dest / "fig_limits_collapse.png", dpi=110)
    plt.close(fig)
    return dest / "fig_limits_collapse.png"


def _markdown(judged: dict) -> str:
    lines = [
        "# The actuator-limit sweeps, judged by docs/replication/RULES.md",
        "",
        "| torque per joint, N m | speed cap, rad/s | claim 1 over its densities |",
        "|---|---|---|",
    ]
    for r in judged["rows"]:
        lines.append(
            f"| {r['joint_torque']:g} | {r['max_joint_speed']:g} | {r['claim1']} "
            f"({r['claim1_detail']}) |"
        )
    lines += [
        "",
        "| torque | cap | density | trials | Pi | distance, m: median [IQR] | front joint, Hz | "
        "phase lag, deg (circular mean, SD) | Strouhal | stride, body lengths | claim 2 | "
        "claim 3 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in judged["cells"]:
        d = c["distance"]
        lag = c["phase_lag_deg"]
        lines.append(
            f"| {c['joint_torque']:g} | {c['max_joint_speed']:g} | {c['fluid_density']:g} | "
            f"{c['trials']} | {c['pi']:.3g} | {d['median']:.3f} [{d['q1']:.3f}, {d['q3']:.3f}] "
            f"| {c['f0_hz']:.2f} | {lag['mean']:+.0f} ({lag['sd']:.0f}) | {c['strouhal']:.2f} | "
            f"{c['stride_body_lengths']:.2f} | {c['claim2']} | {c['claim3']} |"
        )
    return "\n".join(lines) + "\n"


def write_limits(out: Path, dest: Path) -> list[Path]:
    """limits.json, limits.md and the figures of the limits experiment in `out`, into `dest`."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    judged = judge_cells(load_cells(out))
    atomic_json(dest / "limits.json", judged, indent=1)
    (dest / "limits.md").write_text(_markdown(judged))
    if not judged["cells"]:
        return [dest / "limits.json", dest / "limits.md"]
    return [dest / "limits.json", dest / "limits.md", *_figures(judged, dest)]
