"""Figures like the paper's, drawn from an experiment folder's trial bags (no ROS; physics only
to re-simulate the mid-run elites of Fig. 17/19 from their recorded genomes).

`experiment_figures(OUT, FIGDIR)` reads every finished trial's bag (the final best episode and
every generation's statistics) and draws, per condition, the median trial and the spread over
trials:

=========================  =======================================================================
fig09_position.png         x(t) of the final best fish, every density of Table 3: the median trial
                           (by distance) as a line, the interquartile band of x(t) over the trials
fig10_15_joint_angles.png  joint angles of each density's median trial
fig16_bend_unbend.png      mean |omega| while bending and while unbending, per joint and density:
                           median over trials, interquartile bars
fig18_20_fitness.png       best-so-far fitness against generations, air and water: median, IQR band
fig18_20_distance.png      the generation's best individual's distance from the start (the paper's
                           Fig. 18, 20): median, IQR band, every trial
fig17_19_mid_run_elites.png  joint angles of the median trial's generation-100 elite (midrun.json)
                           and final elite, air and water (the mid-run elite re-simulated)
fig23_25_topology.png      water: distance by joint count (every trial), and the median trials'
x(t)
fig_baselines.png          RCGA against CMA-ES (best-so-far against evaluations) and the paper's
                           literal drag law, against the best sine gait of each condition
fig_optimisers.png         the optimisers experiment: every optimiser's best-so-far fitness
                           against episodes used (median, IQR band) and its final distances
                           (from result.json: PPO's trials have no bag)
=========================  =======================================================================
Each figure has a CSV of the numbers drawn.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bags.reader import read_bag
from ..grid import cell
from .bodies_figure import bodies_figure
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
from .paper_figures import (
    median_trial as _median_trial,
)
from .paper_figures import (
    write_csv as _csv,
)
from .replication import experiment_suffix, grid_name

__all__ = ["experiment_figures"]


@dataclass(frozen=True)
class TrialSeries:
    """What the figures take from one trial: its result.json, its final best fish's episode
    from the bag, and its statistics over the generations."""

    result: dict  # result.json: name, trial, seed, distance, fitness, ...
    t: np.ndarray  # (S,) s
    x: np.ndarray  # (S,) forward displacement of the centre of mass, m
    t_joints: np.ndarray  # (S',) s
    theta: np.ndarray  # (S', J) rad
    omega: np.ndarray  # (S', J) rad/s
    generation: np.ndarray  # (G,)
    evaluations: np.ndarray  # (G,)
    best_so_far: np.ndarray  # (G,) best fitness so far
    best_distance: np.ndarray  # (G,) the generation's best individual's distance, m
    mid_run: tuple | None  # (generation, its best genome) of midrun.json's elite, if recorded
    sim: dict  # the trial's simulator settings (the bag's)
    steps: int


def _trials(out: Path, trials: int | None = None) -> dict[str, list[TrialSeries]]:
    """Every finished trial's series (of trials 0 ... trials - 1, if given), by condition."""
    by: dict[str, list[TrialSeries]] = {}
    suffix = experiment_suffix(out)
    for res_path in sorted(Path(out).glob("*/trial-*/result.json")):
        result = json.loads(res_path.read_text())
        if trials is not None and result["trial"] >= trials:
            continue
        if not (res_path.parent / "bag").is_dir():  # a learner's trial (PPO): no genome, no bag
            continue
        bag = read_bag(res_path.parent / "bag")
        episodes = bag.episodes()
        e = episodes[max(episodes)]  # the final best fish (a run through ROS records more)
        stats = bag.stats()
        mid_file = res_path.parent / "midrun.json"
        mid = None
        if mid_file.exists():
            g = json.loads(mid_file.read_text())["generation"]
            mid = (g, np.asarray(stats[g].best_genome.values, dtype=float))
        by.setdefault(grid_name(result["name"], suffix), []).append(
            TrialSeries(
                result=result,
                t=e.t,
                x=e.forward,
                t_joints=e.t_joints,
                theta=e.theta,
                omega=e.omega,
                generation=np.array([m.generation for m in stats]),
                evaluations=np.array([m.evaluations for m in stats]),
                best_so_far=np.array([m.best_fitness_so_far for m in stats]),
                best_distance=np.array([m.best_distance for m in stats]),
                mid_run=mid,
                sim=bag.run["sim"],
                steps=int(bag.run["steps"]),
            )
        )
    return by


def experiment_figures(out: Path, figdir: Path, trials: int | None = None) -> list[Path]:
    """Draw every figure of the module docstring for experiment folder `out` (its first
    `trials` of each condition, if given) into `figdir`."""
    import matplotlib

    matplotlib.use("Agg")

    from fluid_sim_node.config import PAPER_DENSITIES

    figdir = Path(figdir)
    figdir.mkdir(parents=True, exist_ok=True)
    by = _trials(out, trials)
    first = trials
    made = []
    densities = [cell(d, 2) for d in PAPER_DENSITIES if cell(d, 2) in by]
    made += _fig09(by, densities, figdir)
    made += _fig10_15(by, densities, figdir)
    made += _fig16(by, densities, figdir)
    made += _fig18_20(by, figdir)
    made += _mid_run_figures(by, figdir)
    made += _fig23_25(by, figdir)
    made += bodies_figure(out, by, figdir)
    made += _fig_baselines(out, by, figdir)
    made += _optimiser_figure(out, figdir, first)
    return made


def _fig09(by: dict, densities: list, figdir: Path) -> list[Path]:
    """Fig. 9: x(t) of each density's median trial, with the trials' IQR."""
    import matplotlib.pyplot as plt

    curves, rows = [], []
    for k, name in enumerate(densities):
        trials = by[name]
        xs = np.array([t.x for t in trials])
        q1, q3 = np.percentile(xs, [25, 75], axis=0)
        med = _median_trial(trials)
        color = plt.cm.viridis(k / max(1, len(densities) - 1))
        curves.append(Curve(f"{name} (n={len(trials)})", med.t, med.x, (q1, q3), color))
        rows += [
            [name, f"{t:.6f}", repr(float(x)), repr(float(a)), repr(float(b))]
            for t, x, a, b in zip(med.t, med.x, q1, q3)
        ]
    made = []
    made.append(
        fig09_position(
            curves,
            figdir / "fig09_position.png",
            "Final best fish, median trial and IQR over trials (paper Fig. 9)",
        )
    )
    _csv(
        figdir / "fig09_position.csv",
        ["condition", "t_s", "x_median_trial_m", "x_q1_m", "x_q3_m"],
        rows,
    )
    return made


def _fig10_15(by: dict, densities: list, figdir: Path) -> list[Path]:
    """Fig. 10-15: the joint angles of each density's median trial."""
    made, panels, rows = [], [], []
    for name in densities:
        med = _median_trial(by[name])
        th = np.degrees(med.theta)
        panels.append(
            JointPanel(f"{name}, median trial ({med.result['distance']:.3f} m)", med.t_joints, th)
        )
        rows += [
            [name, f"{t:.6f}", *[repr(float(v)) for v in r]] for t, r in zip(med.t_joints, th)
        ]
    made.append(
        fig10_15_joint_angles(
            panels,
            figdir / "fig10_15_joint_angles.png",
            "Joint angles of each density's median trial (paper Fig. 10-15)",
            50,
        )
    )
    _csv(
        figdir / "fig10_15_joint_angles.csv",
        ["condition", "t_s", *[f"theta_{joint_column(j, 2)}_deg" for j in range(2)]],
        rows,
    )
    return made


def _fig16(by: dict, densities: list, figdir: Path) -> list[Path]:
    """Fig. 16: bending against unbending speed, per density and joint."""
    made, groups, rows = [], [], []
    for name in densities:
        res = [t.result for t in by[name]]
        group = []
        for j in range(len(res[0]["bend_speed"])):
            b = np.array([r["bend_speed"][j] for r in res], dtype=float)
            u = np.array([r["unbend_speed"][j] for r in res], dtype=float)
            (bq1, bm, bq3), (uq1, um, uq3) = (np.nanpercentile(x, [25, 50, 75]) for x in (b, u))
            group.append(
                SpeedBar(
                    f"{name.split('-')[0]}\n{joint_name(j, len(res[0]['bend_speed']))}",
                    bm,
                    um,
                    (bm - bq1, bq3 - bm),
                    (um - uq1, uq3 - um),
                )
            )
            rows.append(
                [
                    name,
                    joint_column(j, len(res[0]["bend_speed"])),
                    *[repr(float(v)) for v in (np.nanmedian(b), np.nanmedian(u))],
                ]
            )
        groups.append(group)
    made.append(
        fig16_bend_unbend(
            groups,
            figdir / "fig16_bend_unbend.png",
            "Bending vs unbending speed, median and IQR over trials (paper Fig. 16)",
        )
    )
    _csv(
        figdir / "fig16_bend_unbend.csv",
        ["condition", "joint", "median_bend_rad_s", "median_unbend_rad_s"],
        rows,
    )
    return made


def _fig18_20(by: dict, figdir: Path) -> list[Path]:
    """Fig. 18 and 20: the best-so-far fitness over the generations."""
    made = []
    fpanels, rows = _generation_panels(by, "best_so_far", "median best so far")
    made.append(
        fig18_20_fitness(
            fpanels,
            figdir / "fig18_20_fitness.png",
            "Best-so-far fitness over generations, median and IQR over trials",
        )
    )
    _csv(figdir / "fig18_20_fitness.csv", ["condition", "generation", "q1", "median", "q3"], rows)
    return made


def _fig23_25(by: dict, figdir: Path) -> list[Path]:
    """Fig. 23-25: the topologies in water (x(t), the joint angles, every trial's distance)."""
    from fluid_sim_node.config import WATER_DENSITY

    made = []
    topo = [(n, cell(WATER_DENSITY, n)) for n in (2, 3, 5) if cell(WATER_DENSITY, n) in by]
    if len(topo) > 1:  # a figure of topologies needs more than one
        medians = [(n, _median_trial(by[name])) for n, name in topo]
        made += _paper_topology_figures(medians, figdir)
        made.append(
            fig23_topology(
                {n: [t.result["distance"] for t in by[name]] for n, name in topo},
                figdir / "fig23_25_topology.png",
                "Water: final distance by topology, every trial (Fig. 23's x(t): "
                "fig23_position.png)",
                [Curve(f"{n} joints, median trial", med.t, med.x) for n, med in medians],
            )
        )
        _csv(
            figdir / "fig23_25_topology.csv",
            ["joints", "trial", "distance_m"],
            [
                [n, t.result["trial"], repr(float(t.result["distance"]))]
                for n, name in topo
                for t in by[name]
            ],
        )
    return made


def _fig_baselines(out: Path, by: dict, figdir: Path) -> list[Path]:
    """RCGA against CMA-ES, the paper-law control and the best sine gait, in water."""
    import matplotlib.pyplot as plt

    from fluid_sim_node.config import WATER_DENSITY

    made = []
    water = cell(WATER_DENSITY, 2)
    if water in by and f"{water}-cmaes" in by:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        rows = []
        for name, label in ((water, "RCGA"), (f"{water}-cmaes", "CMA-ES")):
            curves = [t.best_so_far for t in by[name]]
            rows += _band(axes[0], curves, by[name][0].evaluations, label, label, 0.25)
        axes[0].set(
            xlabel="evaluations",
            ylabel="best-so-far fitness [m]",
            title="RCGA vs CMA-ES, water, 2 joints",
        )
        axes[0].grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        names = [n for n in (water, f"{water}-cmaes", f"{water}-paper") if n in by]
        dists = [[t.result["distance"] for t in by[n]] for n in names]
        axes[1].boxplot(dists, tick_labels=[n.replace(water, "water") or "water" for n in names])
        gait_file = Path(out) / (water + experiment_suffix(out)) / "gaits.json"
        if gait_file.exists():
            g = json.loads(gait_file.read_text())
            axes[1].axhline(
                g["distance"], color="k", ls="--", lw=0.8, label=f"best sine gait {g['gait']}"
            )
            axes[1].legend(fontsize=7)
        axes[1].set(
            ylabel="final best fish's distance [m]", title="Baselines and the paper-law control"
        )
        fig.tight_layout()
        made.append(figdir / "fig_baselines.png")
        fig.savefig(made[-1], dpi=120)
        plt.close(fig)
        _csv(
            figdir / "fig_baselines.csv", ["algorithm", "evaluations", "q1", "median", "q3"], rows
        )
    return made


def _paper_topology_figures(medians: list, figdir: Path) -> list[Path]:
    """The paper's own Fig. 23 (x(t) of each topology's best fish, here the median trial's, in
    water), Fig. 24 (the 3-joint best's joint angles) and Fig. 25 (the 5-joint's), with their
    CSVs fig23_position.csv, fig24_joint_angles.csv, fig25_joint_angles.csv."""
    made = [
        fig09_position(
            [Curve(f"{n} joints, median trial {m.result['trial']}", m.t, m.x) for n, m in medians],
            figdir / "fig23_position.png",
            "Water: x(t) of each topology's best fish, median trial (paper Fig. 23)",
        )
    ]
    _csv(
        figdir / "fig23_position.csv",
        ["joints", "trial", "t_s", "x_m"],
        [
            [n, m.result["trial"], f"{t:.6f}", repr(float(x))]
            for n, m in medians
            for t, x in zip(m.t, m.x)
        ],
    )
    for fig, joints in ((24, 3), (25, 5)):
        m = next((m for n, m in medians if n == joints), None)
        if m is None:
            continue
        th = np.degrees(m.theta)
        made.append(
            fig10_15_joint_angles(
                [
                    JointPanel(
                        f"{joints} joints in water, median trial {m.result['trial']} "
                        f"({m.result['distance']:.3f} m)",
                        m.t_joints,
                        th,
                    )
                ],
                figdir / f"fig{fig}_joint_angles.png",
                f"Joint angles of the {joints}-joint best fish (paper Fig. {fig}); joint 1 is "
                "behind the head",
                50,
            )
        )
        _csv(
            figdir / f"fig{fig}_joint_angles.csv",
            ["t_s", *[f"theta_{joint_column(j, joints)}_deg" for j in range(joints)]],
            [[f"{t:.6f}", *[repr(float(v)) for v in r]] for t, r in zip(m.t_joints, th)],
        )
    return made


def _band(ax, curves, evaluations, label: str, key: str, alpha: float) -> list[list]:
    """Best-so-far curves (one per trial) as their median line and interquartile band on `ax`;
    the CSV rows [key, evaluations, q1, median, q3] of what is drawn."""
    ev = np.asarray(evaluations)
    q1, med, q3 = np.percentile(np.asarray(curves, dtype=float), [25, 50, 75], axis=0)
    ax.fill_between(ev, q1, q3, alpha=alpha)
    ax.plot(ev, med, label=f"{label} (n={len(curves)})")
    return [
        [key, int(e), repr(float(x)), repr(float(m)), repr(float(y))]
        for e, x, m, y in zip(ev, q1, med, q3)
    ]


def _optimiser_figure(out: Path, figdir: Path, trials: int | None) -> list[Path]:
    """fig_optimisers.png, when the experiment ran an optimiser beyond the RCGA and CMA-ES."""
    import matplotlib.pyplot as plt

    from fluid_sim_node.config import WATER_DENSITY

    from .replication import OPTIMISER_LABELS, load_results

    results = load_results(out, trials)
    base = cell(WATER_DENSITY, 2)
    present = [
        (a, results[n])
        for a in OPTIMISER_LABELS
        for n in [base if a == "rcga" else f"{base}-{a}"]
        if n in results
    ]
    if not {a for a, _ in present} - {"rcga", "cmaes"}:
        return []
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    rows = []
    for a, rs in present:
        curves = [r["best_so_far"] for r in rs]
        rows += _band(axes[0], curves, rs[0]["evaluations"], OPTIMISER_LABELS[a], a, 0.2)
    axes[0].set(
        xlabel="episodes used",
        ylabel="best-so-far fitness (return) [m]",
        title="The optimisers on the paper's task (water, 2 joints)",
    )
    axes[0].grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[1].boxplot(
        [[r["distance"] for r in rs] for _, rs in present],
        tick_labels=[OPTIMISER_LABELS[a].split(" (")[0] for a, _ in present],
    )
    gait_file = Path(out) / (base + experiment_suffix(out)) / "gaits.json"
    if gait_file.exists():
        g = json.loads(gait_file.read_text())
        axes[1].axhline(
            g["distance"], color="k", ls="--", lw=0.8, label=f"best sine gait {g['gait']}"
        )
        axes[1].legend(fontsize=7)
    axes[1].set(ylabel="final fish's distance in 5 s [m]", title="Final distance per trial")
    axes[1].grid(alpha=0.3, axis="y")
    fig.tight_layout()
    path = figdir / "fig_optimisers.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    _csv(figdir / "fig_optimisers.csv", ["algorithm", "episodes", "q1", "median", "q3"], rows)
    return [path]


def _elite_angles(t: TrialSeries) -> tuple[np.ndarray, np.ndarray]:
    """(t, theta (S, J) rad) of the trial's mid-run elite, re-simulated under its physics: the
    episode the run evaluated, bit for bit (tests/test_experiment.py)."""
    from controller_node import Network
    from evolution_node.evaluator import run_episode
    from fluid_sim_node import SimConfig, open_world

    sim = SimConfig(**t.sim).with_(batch_size=1)
    with open_world(sim) as w:
        out = run_episode(
            w, Network(sim.joints, t.mid_run[1][None], sim.target_limit_deg), t.steps, record=True
        )
    return out.trajectory.t, out.trajectory.theta[:, 0]


def _mid_run_figures(by: dict[str, list[TrialSeries]], figdir: Path) -> list[Path]:
    """Fig. 17/19 (the joint angles of the mid-run and the final elite of the median trial, air
    and water) and Fig. 18/20 as the paper draws them (the best individual's distance from the
    start against the generation, median and IQR over the trials)."""
    return _fig17_19(by, figdir) + _fig18_20_distance(by, figdir)


def _fig17_19(by: dict[str, list[TrialSeries]], figdir: Path) -> list[Path]:
    """Fig. 17/19: the mid-run and the final elite's joint angles, air and water."""
    from fluid_sim_node.config import PAPER_DENSITIES, WATER_DENSITY

    made = []
    fluids = [
        (name, label)
        for name, label in (
            (cell(PAPER_DENSITIES[0], 2), "air"),
            (cell(WATER_DENSITY, 2), "water"),
        )
        if name in by
    ]
    panels, rows = [], []
    for name, label in fluids:
        trials = [t for t in by[name] if t.mid_run is not None]
        if not trials:
            continue
        med = _median_trial(trials)
        g = med.mid_run[0]
        t_mid, th_mid = _elite_angles(med)
        mid_d = med.best_distance[g]
        for tag, t, th, d in (
            (f"generation {g}", t_mid, th_mid, mid_d),
            ("final", med.t_joints, med.theta, med.result["distance"]),
        ):
            panels.append(
                JointPanel(
                    f"{label}, median trial {med.result['trial']}: elite of {tag}, {d:.3f} m",
                    t,
                    np.degrees(th),
                )
            )
            rows += [
                [name, tag, f"{a:.6f}", *[repr(float(v)) for v in np.degrees(r)]]
                for a, r in zip(t, th)
            ]
    if panels:
        made.append(
            fig10_15_joint_angles(
                panels,
                figdir / "fig17_19_mid_run_elites.png",
                "Mid-run and final elites' joint angles (paper Fig. 17 air, Fig. 19 water)",
                50,
            )
        )
        _csv(
            figdir / "fig17_19_mid_run_elites.csv",
            ["condition", "elite", "t_s", *[f"theta_{joint_column(j, 2)}_deg" for j in range(2)]],
            rows,
        )
    return made


def _fig18_20_distance(by: dict[str, list[TrialSeries]], figdir: Path) -> list[Path]:
    """Fig. 18/20 as the paper draws them: the best individual's distance against the
    generation."""
    made = []
    fpanels, rows = _generation_panels(by, "best_distance", "median")
    made.append(
        fig18_20_fitness(
            fpanels,
            figdir / "fig18_20_distance.png",
            "The best individual's distance from the start against the generation (as the "
            "paper draws Fig. 18, 20)",
            ylabel="distance from the start in 5 s [m]",
        )
    )
    _csv(figdir / "fig18_20_distance.csv", ["condition", "generation", "q1", "median", "q3"], rows)
    return made


def _generation_panels(
    by: dict[str, list[TrialSeries]], series: str, label: str
) -> tuple[list[FitnessPanel], list[list]]:
    """Fig. 18 (air) and Fig. 20 (water): `series` of TrialSeries against the generation, the
    median and IQR band over the trials and every trial; and the CSV rows of the band."""
    from fluid_sim_node.config import PAPER_DENSITIES, WATER_DENSITY

    panels, rows = [], []
    for name, title in (
        (cell(PAPER_DENSITIES[0], 2), "air (Fig. 18)"),
        (cell(WATER_DENSITY, 2), "water (Fig. 20)"),
    ):
        if name not in by:
            panels.append(FitnessPanel(title, []))
            continue
        curves = np.array([getattr(t, series) for t in by[name]])
        gen = by[name][0].generation
        q1, med, q3 = np.percentile(curves, [25, 50, 75], axis=0)
        lines = [Curve(f"{label} (n={len(curves)})", gen, med, (q1, q3), band_alpha=0.25)]
        lines += [
            Curve(None, gen, c, color="grey", style={"lw": 0.4, "alpha": 0.5}) for c in curves
        ]
        panels.append(FitnessPanel(title, lines))
        rows += [
            [name, int(g), repr(float(a)), repr(float(m)), repr(float(b))]
            for g, a, m, b in zip(gen, q1, med, q3)
        ]
    return panels, rows
