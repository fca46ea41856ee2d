"""One function per figure of the paper, drawn from plain numbers: the per-bag pipeline
(`figures.analyze`: the best fish of each bag) and the per-experiment pipeline
(`replication_figures.experiment_figures`: the median trial of each condition, IQR over the
trials) both draw through these, so a figure looks and reads the same wherever it comes from.

Each takes what it plots (series with labels, optional IQR bands) and the file to write, and
writes one PNG at 120 dpi.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "Curve",
    "JointPanel",
    "SpeedBar",
    "FitnessPanel",
    "fig09_position",
    "fig10_15_joint_angles",
    "joint_name",
    "joint_column",
    "fig16_bend_unbend",
    "fig18_20_fitness",
    "fig23_topology",
    "median_trial",
    "write_csv",
]


@dataclass(frozen=True)
class Curve:
    """One line, with an optional band (low, high) under it."""

    label: str | None
    x: np.ndarray
    y: np.ndarray
    band: tuple[np.ndarray, np.ndarray] | None = None
    color: object = None  # None: the axes' next colour
    style: dict | None = None  # matplotlib line keywords (ls, lw, alpha)
    band_alpha: float = 0.2


@dataclass(frozen=True)
class JointPanel:
    """One fish's joint angles over time, deg (T, n)."""

    title: str
    t: np.ndarray
    theta_deg: np.ndarray


@dataclass(frozen=True)
class SpeedBar:
    """One joint's mean |omega| while bending and while unbending, with optional IQR errors."""

    tick: str
    bend: float
    unbend: float
    bend_err: tuple[float, float] | None = None  # (below, above)
    unbend_err: tuple[float, float] | None = None


@dataclass(frozen=True)
class FitnessPanel:
    """One panel of fitness against generations."""

    title: str | None
    curves: list[Curve]


def median_trial(trials: list):
    """The trial of the median final distance (the lower one of an even count)."""
    order = sorted(trials, key=lambda t: t.result["distance"])
    return order[(len(order) - 1) // 2]


def write_csv(path: Path, header: list[str], rows) -> None:
    """A figure's CSV: the header, then the rows."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw(ax, c: Curve) -> None:
    color = {} if c.color is None else {"color": c.color}  # (color=None is not "the next one")
    if c.band is not None:
        ax.fill_between(c.x, c.band[0], c.band[1], **color, alpha=c.band_alpha)
    label = {} if c.label is None else {"label": c.label}
    ax.plot(c.x, c.y, **color, **label, **(c.style or {}))


def _write(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    _plt().close(fig)
    return path


def fig09_position(curves: list[Curve], path: Path, title: str) -> Path:
    """Paper Fig. 9: the forward displacement x(t) of the best fish, m."""
    fig, ax = _plt().subplots(figsize=(7.5, 4.5))
    for c in curves:
        _draw(ax, c)
    ax.set(xlabel="time [s]", ylabel="forward displacement x [m]", title=title)
    ax.grid(alpha=0.3)
    if any(c.label for c in curves):
        ax.legend(fontsize=7)
    return _write(fig, path)


def joint_name(i: int, n: int) -> str:
    """Joint i (0-based, from the head) of n, as every figure, CSV and report names it: joints
    are numbered from 1 at the head, the first marked front and the last tail."""
    mark = " (front)" if i == 0 and n > 1 else " (tail)" if i == n - 1 and n > 1 else ""
    return f"joint {i + 1}{mark}"


def joint_column(i: int, n: int) -> str:
    """joint_name as a CSV column or value: joint1_front, joint2, joint3_tail."""
    return joint_name(i, n).replace(" (", "_").replace(")", "").replace(" ", "")


def fig10_15_joint_angles(
    panels: list[JointPanel], path: Path, title: str, limit_deg: float
) -> Path:
    """Paper Fig. 10-15: the joint angles of the best fish over time, one panel a fish."""
    n = max(1, len(panels))
    fig, axes = _plt().subplots(n, 1, figsize=(7.5, 1.9 * n + 0.6), squeeze=False, sharex=True)
    for ax, p in zip(axes[:, 0], panels):
        n = p.theta_deg.shape[1]
        for i in range(n):
            ax.plot(p.t, p.theta_deg[:, i], label=joint_name(i, n))
        ax.set(ylabel="deg", title=p.title, ylim=(-limit_deg, limit_deg))
        ax.title.set_fontsize(8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=5, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title)
    return _write(fig, path)


def fig16_bend_unbend(groups: list[list[SpeedBar]], path: Path, title: str) -> Path:
    """Paper Fig. 16 (eq. 9): bending against unbending speed per joint; one group a fish or a
    condition."""
    fig, ax = _plt().subplots(figsize=(8, 4))
    ticks, pos = [], 0.0
    for group in groups:
        for bar in group:
            for off, value, err, color, label in (
                (0, bar.bend, bar.bend_err, "tab:blue", "bending"),
                (0.8, bar.unbend, bar.unbend_err, "tab:orange", "unbending"),
            ):
                ax.bar(
                    pos + off,
                    value,
                    yerr=None if err is None else [[err[0]], [err[1]]],
                    color=color,
                    capsize=2,
                    label=label if pos == 0 else None,
                )
            ticks.append((pos + 0.4, bar.tick))
            pos += 2
        pos += 1
    ax.set_xticks([t for t, _ in ticks], [label for _, label in ticks], fontsize=6)
    ax.set(ylabel="mean |omega| [rad/s]", title=title)
    ax.legend(fontsize=8)
    return _write(fig, path)


def fig18_20_fitness(
    panels: list[FitnessPanel],
    path: Path,
    title: str | None,
    ylabel: str = "fitness (eq. 11) [m]",
) -> Path:
    """Paper Fig. 18 and 20: fitness (eq. 11), or the best individual's distance from the start
    as the paper draws them, against the generation; one panel a fluid (or all bags in one)."""
    fig, axes = _plt().subplots(
        1, len(panels), figsize=(5 * len(panels) + 2 * (len(panels) == 1), 4), squeeze=False
    )
    for ax, panel in zip(axes[0], panels):
        if not panel.curves:
            ax.set_visible(False)
            continue
        for c in panel.curves:
            _draw(ax, c)
        ax.set(xlabel="generation", ylabel=ylabel, title=panel.title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return _write(fig, path)


def fig23_topology(
    distances: dict, path: Path, title: str, curves: list[Curve] | None = None, xlabel="joints"
) -> Path:
    """Paper Fig. 23 (and 24-25 when `curves`, the x(t) of a fish per joint count, are given):
    the best fish's distance by joint count (or by body: keys of any kind, in their order when
    not numbers), every trial or bag a point."""
    joints = sorted(distances) if all(isinstance(k, int) for k in distances) else list(distances)
    fig, axes = _plt().subplots(
        1, 2 if curves else 1, figsize=(10 if curves else 5, 4), squeeze=False
    )
    ax = axes[0, 0]
    ax.boxplot([distances[n] for n in joints], tick_labels=[str(n) for n in joints])
    for k, n in enumerate(joints, start=1):
        ax.plot(np.full(len(distances[n]), k), distances[n], "o", ms=3, alpha=0.6)
    ax.set(xlabel=xlabel, ylabel="final best fish's distance [m]", title=title)
    if curves:
        for c in curves:
            _draw(axes[0, 1], c)
        axes[0, 1].set(xlabel="time [s]", ylabel="x [m]", title="Median trials' x(t) (as Fig. 23)")
        axes[0, 1].grid(alpha=0.3)
        axes[0, 1].legend(fontsize=7)
    return _write(fig, path)
