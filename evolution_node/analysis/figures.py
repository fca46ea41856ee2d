"""`fluidfish analyze`: bags -> the paper's figures (PNG), their numbers (CSV + Markdown), a GIF.

Figures (one line, bar group or panel per bag):

- fig09_position.png: the best individual's forward displacement x(t) (paper Fig. 9);
- fig10_15_joint_angles.png: its joint angles over time (Fig. 10-15);
- fig16_bend_unbend.png: mean |omega| while bending (|theta| growing) and unbending, per joint
(Fig. 16);
- fig18_20_fitness.png: best and mean fitness over generations (Fig. 18, 20);
- fig23_topology.png: the best individual's distance by joint count (Fig. 23);
- <bag>_best.gif: the best individual swimming, side view (x-z), drawn from the bag's poses.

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

__all__ = ["analyze", "bag_series", "bend_unbend_speeds", "wave_lag"]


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
        out["amplitude_deg"] = np.degrees(th.std(axis=0))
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


def analyze(bags: list[RunBag], out: Path, gif: bool = True) -> dict:
    """Write every figure, table and GIF for `bags` into `out`; return the plotted numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    series = [bag_series(b) for b in bags]
    with_ep = [s for s in series if s["episode_generation"] is not None]

    fig, ax = plt.subplots(figsize=(7, 4))
    for s in with_ep:
        ax.plot(s["t"], s["x"], label=s["label"])
    ax.set(
        xlabel="time [s]",
        ylabel="forward displacement x [m]",
        title="Best individual's position (paper Fig. 9)",
    )
    _save(fig, ax, out / "fig09_position.png")

    n = max(1, len(with_ep))
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.2 * n + 0.5), squeeze=False)
    for ax, s in zip(axes[:, 0], with_ep):
        for i in range(s["theta_deg"].shape[1]):
            ax.plot(s["t_joints"], s["theta_deg"][:, i], label=f"theta_{i + 1}")
        ax.set(ylabel="angle [deg]", title=s["label"], ylim=(-35, 35))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=5)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle("Joint angles of the best individual (paper Fig. 10-15)")
    fig.tight_layout()
    fig.savefig(out / "fig10_15_joint_angles.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    pos, ticks = 0, []
    for s in with_ep:
        for i, (b, u) in enumerate(zip(s["bend_speed"], s["unbend_speed"])):
            ax.bar(pos, b, color="tab:blue", label="bending" if pos == 0 else None)
            ax.bar(pos + 0.8, u, color="tab:orange", label="unbending" if pos == 0 else None)
            ticks.append((pos + 0.4, f"{Path(s['path']).name}\njoint {i + 1}"))
            pos += 2
        pos += 1
    ax.set_xticks([t for t, _ in ticks], [label for _, label in ticks], fontsize=6)
    ax.set(
        ylabel="mean |omega| [rad/s]", title="Bending vs unbending speed (paper Fig. 16, eq. 9)"
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig16_bend_unbend.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    for k, s in enumerate(series):
        color = f"C{k % 10}"
        ax.plot(s["generation"], s["best_fitness"], color=color, label=f"best, {s['label']}")
        ax.plot(
            s["generation"], s["mean_fitness"], color=color, ls="--", label=f"mean, {s['label']}"
        )
    ax.set(
        xlabel="generation",
        ylabel="fitness (eq. 11) [m]",
        title="Fitness over generations (paper Fig. 18, 20)",
    )
    _save(fig, ax, out / "fig18_20_fitness.png")

    topo: dict = {}
    for s in with_ep:
        topo.setdefault(int(s["run"].get("sim", {}).get("joints", 0)), []).append(s["distance"])
    joints = sorted(topo)
    fig, ax = plt.subplots(figsize=(5, 4))
    means = [float(np.mean(topo[j])) for j in joints]
    stds = [float(np.std(topo[j])) for j in joints]
    ax.bar([str(j) for j in joints], means, yerr=stds, capsize=4, color="tab:green")
    ax.set(
        xlabel="joints", ylabel="best individual's distance [m]", title="Topology (paper Fig. 23)"
    )
    fig.tight_layout()
    fig.savefig(out / "fig23_topology.png", dpi=120)
    plt.close(fig)

    _tables(series, with_ep, topo, out)
    if gif:
        for s in with_ep:
            _gif(s, out / f"{Path(s['path']).name}_best.gif")
    return {"series": series, "topology": topo}


def _tables(series, with_ep, topo, out: Path) -> None:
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
            for i in range(s["theta_deg"].shape[1]):
                w.writerows(
                    [s["path"], repr(float(t)), i + 1, repr(float(v))]
                    for t, v in zip(s["t_joints"], s["theta_deg"][:, i])
                )
    with open(out / "fig16_bend_unbend.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["bag", "joint", "bend_speed", "unbend_speed"])
        for s in with_ep:
            w.writerows(
                [s["path"], i + 1, repr(float(b)), repr(float(u))]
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
    lines = [
        "| bag | condition | generations | best fitness | best distance [m] | bend / unbend speed "
        "per joint [rad/s] "
        "| amplitude per joint [deg] | tail lag [s] |",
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
                f"| {Path(s['path']).name} | {s['label']} | {gens} | {best} | {s['distance']:.4g} "
                f"| {speeds} "
                f"| {amp} | {s['tail_lag_s']:.3f} |"
            )
        else:
            lines.append(
                f"| {Path(s['path']).name} | {s['label']} | {gens} | {best} | - | - | - | - |"
            )
    (out / "summary.md").write_text("# Fluid Fish analysis\n\n" + "\n".join(lines) + "\n")


def _gif(s: dict, path: Path) -> None:
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    pos, quat = s["positions"], s["orientations"]
    box = float(s["run"].get("sim", {}).get("body_length", 0.3)) / (pos.shape[1])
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
        ax.plot([], [], lw=4, color="tab:orange" if j == 0 else "tab:blue")[0]
        for j in range(pos.shape[1])
    ]
    title = ax.set_title("")

    def draw(k):
        for j, ln in enumerate(lines):
            ln.set_data([a[k, j, 0], b[k, j, 0]], [a[k, j, 2], b[k, j, 2]])
        title.set_text(
            f"{s['label']}, generation {s['episode_generation']}, t = {s['t'][k]:.2f} s"
        )
        return lines

    FuncAnimation(fig, draw, frames=frames, blit=False).save(path, writer=PillowWriter(fps=20))
    plt.close(fig)


def _save(fig, ax, path: Path) -> None:
    """Grid, legend, tight layout, save at 120 dpi, close: the end of a one-axes figure."""
    import matplotlib.pyplot as plt

    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
