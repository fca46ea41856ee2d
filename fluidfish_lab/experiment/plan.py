"""An experiment folder's plan: OUT/experiment.json (this module owns it), checked on --resume,
and the trials still to run."""

from __future__ import annotations

import json
from pathlib import Path

from fluid_sim_node.body import shown as _shown
from fluid_sim_node.config import PHYSICS_VERSION
from fluidfish.files import atomic_json

from ..grid import (
    PPO_SETTINGS,
    VARIANT_NAMES,
    ExperimentError,
    TrialSpec,
    conditions,
    trial_seed,
)

__all__ = ["plan", "atomic_json", "read_experiment", "write_trial_timing"]


def read_experiment(out: Path) -> dict:
    """OUT/experiment.json, what an experiment was asked to be, with the values an experiment
    made before a setting existed had (ExperimentError in one line if it cannot be read)."""
    try:
        saved = json.loads((Path(out) / "experiment.json").read_text())
    except (OSError, ValueError) as exc:
        raise ExperimentError(f"cannot read {Path(out) / 'experiment.json'}: {exc}") from None
    if not isinstance(saved, dict):
        raise ExperimentError(f"{Path(out) / 'experiment.json'} holds no experiment")
    saved.setdefault("engine", "pybullet")  # experiments from before the engine choice
    saved.setdefault("ppo", False)
    saved.setdefault("via_ros", False)  # experiments from before it was kept
    for name in VARIANT_NAMES:  # ... and before each physics variant
        saved.setdefault(name, None)
    return saved


def write_trial_timing(folder: Path, wall_s: float, resumed: bool) -> None:
    """The trial's timing.json: its wall time in this process (the machine's, not the run's:
    kept out of result.json, which a rerun reproduces bit for bit), and whether it was resumed
    (then the time is only its last part)."""
    atomic_json(Path(folder) / "timing.json", {"wall_s": wall_s, "resumed": bool(resumed)})


def plan(
    out: Path,
    kind: str,
    trials: int,
    generations: int,
    population: int,
    seed: int,
    algorithm: str,
    drag_model: str,
    baselines: bool,
    resume: bool,
    densities=None,
    via_ros: bool = False,
    engine: str = "pybullet",
    ppo: bool = False,
    bodies=None,
    **variants,
) -> list[TrialSpec]:
    """Check or create OUT/experiment.json; the trials still to run (finished ones left out).
    variants: the physics every condition changes (`grid.VARIANTS`' names; None = default).
    Only --trials may grow on resume, and ppo may be added (its trials are new conditions)."""
    conds = conditions(
        kind, algorithm, drag_model, baselines, densities, engine, ppo, bodies, **variants
    )
    request = dict(
        kind=kind, trials=trials, generations=generations, population=population, seed=seed,
        algorithm=algorithm, drag_model=drag_model, baselines=baselines,
        densities=list(densities) if densities else None, physics_version=PHYSICS_VERSION,
        engine=engine, ppo=ppo,
        via_ros=bool(via_ros),  # kept: a resume runs its trials the same way
        **{name: variants.get(name) for name in VARIANT_NAMES},
        # the URDFs' texts, only where given (experiments without keep their file unchanged)
        **({"bodies": list(bodies)} if bodies else {}),
    )  # fmt: skip
    _keep_request(out, request, resume, ppo)
    specs = []  # trial-major: a partial run has the same trials done in every condition
    for k in range(request["trials"]):
        for c in conds:
            folder = out / c.name / f"trial-{k:02d}"
            if (folder / "result.json").exists():
                if c.algorithm == "ppo":
                    _check_ppo_trial(folder)
                continue
            specs.append(
                TrialSpec(
                    str(folder),
                    c,
                    k,
                    trial_seed(seed, k),
                    generations,
                    population,
                    steps=c.steps,
                    via_ros=via_ros,
                )
            )
    return specs


def _keep_request(out: Path, request: dict, resume: bool, ppo: bool) -> None:
    """Write the request into OUT/experiment.json, or check it against the one a resumed
    experiment holds (only --trials may grow, and PPO be added); ExperimentError in one
    line otherwise."""
    meta = out / "experiment.json"
    if meta.exists():
        if not resume:
            raise ExperimentError(
                f"{out} already holds an experiment; add --resume to continue it, "
                "or choose another --out (results are never overwritten)"
            )
        saved = read_experiment(out)
        fixed = [k for k in request if k != "trials"]  # only --trials may grow
        if ppo and not saved["ppo"]:
            saved["ppo"] = True  # PPO's trials are added, nothing run changes
        differ = [
            f"{k} {_shown(saved.get(k))} -> {_shown(request[k])}"
            for k in fixed
            if saved.get(k) != request[k]
        ]
        if differ:
            raise ExperimentError(
                f"--resume of {out} with other settings ({'; '.join(differ)}); only "
                "--trials may grow"
            )
        if request["trials"] < saved["trials"]:
            request["trials"] = saved["trials"]
    elif out.exists() and any(out.iterdir()):
        raise ExperimentError(
            f"{out} exists and is not an experiment folder; choose another --out"
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_json(meta, request)
    except OSError as exc:
        raise ExperimentError(
            f"cannot write the experiment into {out}: {exc.strerror or exc}"
        ) from None


def _check_ppo_trial(folder: Path) -> None:
    """A finished PPO trial was trained with today's settings, or the resume stops: a table
    that mixed two ways of training PPO would compare neither."""
    try:
        saved = json.loads((folder / "result.json").read_text()).get("ppo") or {}
    except (OSError, json.JSONDecodeError) as exc:
        raise ExperimentError(f"cannot read {folder / 'result.json'}: {exc}") from None
    differ = [
        f"{k} {saved.get(k)!r} -> {v!r}" for k, v in PPO_SETTINGS.items() if saved.get(k) != v
    ]
    if differ:
        raise ExperimentError(
            f"{folder} was trained with other PPO settings ({'; '.join(differ)}): move the ppo "
            "folder away to train it again, or choose another --out"
        )
