"""`fluidfish analyze`: bags -> the paper's figures (PNG), their numbers (CSV + Markdown), a GIF.

Figures (one line, bar group or panel per bag), drawn by the same functions as an experiment's
(`paper_figures`, one per figure of the paper):

- fig09_position.png: the best individual's forward displacement x(t) (paper Fig. 9);
- fig10_15_joint_angles.png: its joint angles over time (Fig. 10-15);
- fig16_bend_unbend.png: mean |omega| while bending (|theta| growing) and unbending, per joint
  (Fig. 16);
- fig18_20_fitness.png: best and mean fitness over generations (Fig. 18, 20);
- fig23_topology.png: the best individual's distance by joint count (Fig. 23), when the bags
  hold more than one joint count (fig23_topology.csv always);
- <bag>_best.gif: the best individual swimming, side view (x-z), drawn from the bag's poses
  (<bag>: the bag's folder name, with its parents as far as two bags of one name need them).

"Best individual" = the recorded episode of the generation with the highest best fitness.
Every number plotted is returned by `analyze()` and written to the CSV files.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from fluid_sim_node.fluid import quat_to_matrix

from ..bags.reader import RunBag
from .paper_figures import (
    Curve,
    FitnessPanel,
    JointPanel,
    SpeedBar,
    fig09_position,
    fig10_15_joint_angles,
    fig16_bend_unbend,
    fig18_20_fitness,
    fig23_topology,
    joint_column,
    joint_name,
)

__all__ = [
    "analyze",
    "bag_series",
    "bend_unbend_speeds",
    "wave_lag",
    "trajectory_measures",
    "swim_gif",
    "unique_names",
]


def unique_names(paths: list[str]) -> list[str]:
    """Each bag's folder name, with as many parent folders as tell it from the others
    (`demo-1/bag`, `demo-2/bag` for two folders both named `bag`)."""
    parts = [Path(p).resolve().parts for p in paths]
    names = []
    for i, mine in enumerate(parts):
        k = 1
        while k < len(mine) and any(
            j != i and other[-k:] == mine[-k:] for j, other in enumerate(parts)
        ):
            k += 1
        names.append("/".join(mine[-k:]))
    return names


def bag_series(bag: RunBag) -> dict:
    """The numbers behind every figure for one bag."""
    stats = bag.stats()
    episodes = bag.episodes()
    out = {
        "label": bag.label,
        "path": str(bag.path),
        "run": bag.run,
        "generation": np.array([m.generation for m in stats]),
        "best_fitness": np.array([m.best_fitness for m in stats]),
        "mean_fitness": np.array([m.mean_fitness for m in stats]),
        "best_so_far": np.array([m.best_fitness_so_far for m in stats]),
        "episode_generation": None,
    }
    if episodes:
        fit = {m.generation: m.best_fitness for m in stats}
        gen = max(episodes, key=lambda g: fit.get(g, -math.inf))
        e = episodes[gen]
        out.update(
            episode_generation=gen,
            t=e.t,
            x=e.forward,
            t_joints=e.t_joints,
            theta_deg=np.degrees(e.theta),
            omega=e.omega,
            positions=e.positions,
            orientations=e.orientations,
        )
        th, om = e.theta, e.omega
        out["bend_speed"], out["unbend_speed"] = bend_unbend_speeds(th, om)
        from .rhythm import joint_rhythm

        # One amplitude everywhere (episode, experiments, here): half the peak-to-peak range of
        # the episode's second half (rhythm.joint_rhythm).
        out["amplitude_deg"] = joint_rhythm(th, float(np.diff(e.t_joints[:2])[0]))[1]
        out["tail_lag_s"] = wave_lag(th[:, 0], th[:, -1], float(np.diff(e.t_joints[:2])[0]))
        out["distance"] = float(out["x"][-1])
    return out


def bend_unbend_speeds(theta: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean |omega| (n,) in rad/s while each joint bends (moves away from straight, theta omega >
    0)
    and while it unbends (theta omega < 0): paper eq. 9 / Fig. 16. NaN where it never does."""
    bending, unbending = theta * omega > 0, theta * omega < 0
    n = theta.shape[1]
    bend = np.array(
        [
            np.abs(omega[bending[:, i], i]).mean() if bending[:, i].any() else np.nan
            for i in range(n)
        ]
    )
    unbend = np.array(
        [
            np.abs(omega[unbending[:, i], i]).mean() if unbending[:, i].any() else np.nan
            for i in range(n)
        ]
    )
    return bend, unbend


def wave_lag(front: np.ndarray, back: np.ndarray, dt: float) -> float:
    """Delay (s) of `back` behind `front` at the cross-correlation peak (+ = wave runs front to
    back)."""
    a, b = front - front.mean(), back - back.mean()
    if not a.any() or not b.any():
        return float("nan")
    n = len(a)
    lags = np.arange(-n // 4, n // 4 + 1)
    corr = [np.dot(a[max(0, -k) : n - max(0, k)], b[max(0, k) : n - max(0, -k)]) for k in lags]
    return float(lags[int(np.argmax(corr))] * dt)


def analyze(bags: list[RunBag], out: Path, gif: bool = True, log=lambda line: None) -> dict:
    """Write every figure, table and GIF for `bags` into `out`; return the plotted numbers."""
    out.mkdir(parents=True, exist_ok=True)
    log(f"figures of {len(bags)} bag(s)")
    series = [bag_series(b) for b in bags]
    for s, name in zip(series, unique_names([s["path"] for s in series])):
        s["name"] = name
    with_ep = [s for s in series if s["episode_generation"] is not None]
    fig09_position(
        [Curve(s["label"], s["t"], s["x"]) for s in with_ep],
        out / "fig09_position.png",
        "Best individual's position (paper Fig. 9)",
    )
    fig10_15_joint_angles(
        [JointPanel(s["label"], s["t_joints"], s["theta_deg"]) for s in with_ep],
        out / "fig10_15_joint_angles.png",
        "Joint angles of the best individual (paper Fig. 10-15)",
        35,
    )
    fig16_bend_unbend(
        [
            [
                SpeedBar(f"{s['name']}\n{joint_name(i, len(s['bend_speed']))}", b, u)
                for i, (b, u) in enumerate(zip(s["bend_speed"], s["unbend_speed"]))
            ]
            for s in with_ep
        ],
        out / "fig16_bend_unbend.png",
        "Bending vs unbending speed (paper Fig. 16, eq. 9)",
    )
    lines = []
    for k, s in enumerate(series):
        color = f"C{k % 10}"
        lines.append(Curve(f"best, {s['label']}", s["generation"], s["best_fitness"], color=color))
        lines.append(
            Curve(
                f"mean, {s['label']}",
                s["generation"],
                s["mean_fitness"],
                color=color,
                style={"ls": "--"},
            )
        )
    fig18_20_fitness(
        [FitnessPanel("Fitness over generations (paper Fig. 18, 20)", lines)],
        out / "fig18_20_fitness.png",
        None,
    )
    topo: dict = {}
    for s in with_ep:
        topo.setdefault(int(s["run"].get("sim", {}).get("joints", 0)), []).append(s["distance"])
    if len(topo) > 1:  # a figure of topologies needs more than one
        fig23_topology(topo, out / "fig23_topology.png", "Distance by topology (paper Fig. 23)")
    _tables(series, with_ep, topo, out)
    if gif:
        for k, s in enumerate(with_ep):
            log(f"GIF {k + 1} of {len(with_ep)}: {s['name']} (about 10 s each)")
            _gif(s, out / f"{s['name'].replace('/', '_')}_best.gif")
    return {"series": series, "topology": topo}


def _tables(series, with_ep, topo, out: Path) -> None:
    """The figures' CSVs, summary.csv and summary.md of an analysed set of bags."""
    _figure_tables(series, with_ep, topo, out)
    _summary_csv(series, out)
    _summary_md(series, out)


def _figure_tables(series, with_ep, topo, out: Path) -> None:
    """Each figure's data as CSV (floats as repr: exact)."""
    with open(out / "fig09_position.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["bag", "t", "x"])
        for s in with_ep:
            w.writerows(
                [s["path"], repr(float(t)), repr(float(x))] for t, x in zip(s["t"], s["x"])
            )
    with open(out / "fig10_15_joint_angles.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["bag", "t", "joint", "theta_deg"])
        for s in with_ep:
            n = s["theta_deg"].shape[1]
            for i in range(n):
                w.writerows(
                    [s["path"], repr(float(t)), joint_column(i, n), repr(float(v))]
                    for t, v in zip(s["t_joints"], s["theta_deg"][:, i])
                )
    with open(out / "fig16_bend_unbend.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["bag", "joint", "bend_speed", "unbend_speed"])
        for s in with_ep:
            n = len(s["bend_speed"])
            w.writerows(
                [s["path"], joint_column(i, n), repr(float(b)), repr(float(u))]
                for i, (b, u) in enumerate(zip(s["bend_speed"], s["unbend_speed"]))
            )
    with open(out / "fig18_20_fitness.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["bag", "generation", "best_fitness", "mean_fitness", "best_so_far"])
        for s in series:
            w.writerows(
                [s["path"], int(g), repr(float(b)), repr(float(m)), repr(float(bs))]
                for g, b, m, bs in zip(
                    s["generation"], s["best_fitness"], s["mean_fitness"], s["best_so_far"]
                )
            )
    with open(out / "fig23_topology.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["joints", "runs", "mean_distance", "std_distance"])
        w.writerows(
            [j, len(topo[j]), repr(float(np.mean(topo[j]))), repr(float(np.std(topo[j])))]
            for j in sorted(topo)
        )


def _summary_csv(series, out: Path) -> None:
    """summary.csv: a row per bag."""
    with open(out / "summary.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "bag",
                "fluid_density",
                "joints",
                "seed",
                "generations",
                "best_fitness",
                "episode_generation",
                "distance",
                "bend_speed",
                "unbend_speed",
                "amplitude_deg",
                "tail_lag_s",
            ]
        )
        for s in series:
            sim = s["run"].get("sim", {})
            has = s["episode_generation"] is not None
            w.writerow(
                [
                    s["path"],
                    sim.get("fluid_density"),
                    sim.get("joints"),
                    s["run"].get("seed"),
                    len(s["generation"]),
                    repr(float(s["best_so_far"][-1])) if len(s["generation"]) else "",
                    s["episode_generation"] if has else "",
                    repr(s["distance"]) if has else "",
                    " ".join(repr(float(v)) for v in s["bend_speed"]) if has else "",
                    " ".join(repr(float(v)) for v in s["unbend_speed"]) if has else "",
                    " ".join(repr(float(v)) for v in s["amplitude_deg"]) if has else "",
                    repr(s["tail_lag_s"]) if has else "",
                ]
            )


def _summary_md(series, out: Path) -> None:
    """summary.md: the same rows for the eye."""
    lines = [
        "| bag | condition | generations | best fitness | best distance [m] | bend / unbend speed "
        "per joint [rad/s] "
        "| amplitude per joint [deg, half peak-to-peak] | tail lag [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in series:
        gens = len(s["generation"])
        best = f"{s['best_so_far'][-1]:.4g}" if gens else "-"
        if s["episode_generation"] is not None:
            speeds = ", ".join(
                f"{b:.2f} / {u:.2f}" for b, u in zip(s["bend_speed"], s["unbend_speed"])
            )
            amp = ", ".join(f"{a:.1f}" for a in s["amplitude_deg"])
            lines.append(
                f"| {s['name']} | {s['label']} | {gens} | {best} | {s['distance']:.4g} "
                f"| {speeds} "
                f"| {amp} | {s['tail_lag_s']:.3f} |"
            )
        else:
            lines.append(f"| {s['name']} | {s['label']} | {gens} | {best} | - | - | - | - |")
    (out / "summary.md").write_text("# Fluid Fish analysis\n\n" + "\n".join(lines) + "\n")


def box_lengths(sim: dict, bodies: int) -> list[float]:
    """Each box's length, m, of a run's recorded simulator settings: its robot_description's
    boxes, else the built-in fish's equal ones (body_length / bodies)."""
    if sim.get("robot_description"):
        from fluid_sim_node.body import parse_urdf

        return [size[0] for size in parse_urdf(sim["robot_description"]).sizes]
    return [float(sim.get("body_length", 0.3)) / bodies] * bodies


def _gif(s: dict, path: Path) -> None:
    positions = np.asarray(s["positions"])
    swim_gif(
        positions,
        s["orientations"],
        s["t"],
        box_lengths(s["run"].get("sim", {}), positions.shape[1]),
        lambda t: f"{s['label']}, generation {s['episode_generation']}, t = {t:.2f} s",
        path,
    )


def swim_gif(positions, orientations, t, lengths, title, path: Path) -> None:
    """The fish swimming, side view (x forward, z up), as an animated GIF at 20 frames/s (every
    third step): each box a thick line, the head orange and labelled. positions (T, B, 3),
    orientations (T, B, 4) of the boxes, lengths (B,) theirs, m; title(t) the frame's title."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    pos, quat = np.asarray(positions), np.asarray(orientations)
    box = np.asarray(lengths, dtype=float)[None, :, None]  # (1, B, 1)
    R = quat_to_matrix(quat)  # (T, B, 3, 3)
    half = R[..., :, 0] * (box / 2)  # body x axis, half a box
    a, b = pos - half, pos + half
    frames = range(0, len(pos), 3)
    fig, ax = plt.subplots(figsize=(6, 3))
    xs = np.concatenate([a[..., 0].ravel(), b[..., 0].ravel()])
    zs = np.concatenate([a[..., 2].ravel(), b[..., 2].ravel()])
    ax.set(
        xlim=(xs.min() - 0.05, xs.max() + 0.05),
        ylim=(zs.min() - 0.05, zs.max() + 0.05),
        xlabel="x [m]",
        ylabel="z [m]",
        aspect="equal",
    )
    lines = [
        ax.plot(
            [],
            [],
            lw=4,
            color="tab:orange" if j == 0 else "tab:blue",
            label="head" if j == 0 else None,
        )[0]
        for j in range(pos.shape[1])
    ]
    ax.legend(loc="upper right", fontsize=7)
    heading = ax.set_title("")

    def draw(k):
        for j, ln in enumerate(lines):
            ln.set_data([a[k, j, 0], b[k, j, 0]], [a[k, j, 2], b[k, j, 2]])
        heading.set_text(title(t[k]))
        return lines

    FuncAnimation(fig, draw, frames=frames, blit=False).save(path, writer=PillowWriter(fps=20))
    plt.close(fig)


def trajectory_measures(
    th: np.ndarray, om: np.ndarray, time_step: float, distance: float, fitness: float
) -> dict:
    """episode_measures' numbers of an episode's joint angles and speeds, (steps, joints)."""
    from .rhythm import joint_rhythm

    freq, amp = joint_rhythm(th, time_step)
    bend, unbend = bend_unbend_speeds(th, om)
    return {
        "distance": distance,
        "fitness": fitness,
        "lag_s": wave_lag(th[:, 0], th[:, -1], time_step),
        "amplitude_deg": amp.tolist(),
        "frequency_hz": freq.tolist(),
        "amplitude_ratio": float(amp[-1] / amp[0]) if amp[0] > 0 else math.nan,
        "bend_speed": bend.tolist(),
        "unbend_speed": unbend.tolist(),
        "unbend_over_bend": (unbend / bend).tolist(),
    }
