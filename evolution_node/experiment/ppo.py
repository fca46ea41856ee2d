"""PPO (stable-baselines3) on the paper's task at the optimisers' budget: one trial of the
optimisers experiment's `ppo` condition, through the Gymnasium environment, to the same
result.json and generations.csv as a GA trial (this module owns them for PPO's trials).

The budget is the GA's: `generations` rollouts of one episode of every one of `population`
environments (30 x 250 = 7 500 episodes of 300 steps), so that a row of generations.csv is,
as for the GA, `population` episodes: their best, mean and worst return (the return is the
fitness, eq. 11), the best one's distance and the best return so far. Settings: the RL Zoo's for
Swimmer (gamma 0.9999, observations and rewards normalised by VecNormalize), one episode per
environment per rollout (n_steps = steps), 10 epochs of 10 minibatches, everything else
stable-baselines3's defaults; torch on the CPU with `threads` threads, seeded with the trial's
seed. The trial's final fish is the deterministic policy (the mean action) after training, so
its result's distance is that policy's; `best_fitness` is the best training episode's return,
which a stochastic policy swam once. An interrupted PPO trial starts again from zero (torch's
optimiser state is not replayed as the GA's evaluations are), to the same result.
"""

from __future__ import annotations

import csv
import shutil
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from fluid_sim_node.config import PHYSICS_VERSION, SimConfig

from ..grid import ExperimentError, TrialSpec
from ..results import COLUMNS
from .plan import atomic_json, write_trial_timing

__all__ = ["run_ppo_trial", "PPO_SETTINGS"]

#: stable-baselines3 PPO's settings that are not its defaults (the module docstring).
PPO_SETTINGS = {"gamma": 0.9999, "n_epochs": 10, "minibatches": 10}


def _imports():
    try:
        import gymnasium as gym
        import stable_baselines3
        import torch
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    except ImportError as exc:
        raise ExperimentError(
            f"the ppo condition needs stable-baselines3 and torch ({exc.name} is not "
            "installed): make rl-setup (about 3 GB of wheels)"
        ) from None
    import fluid_sim_node.gym_env  # noqa: F401  (registers the environment)

    return gym, stable_baselines3, torch, DummyVecEnv, VecNormalize


def env_kwargs(spec: TrialSpec) -> dict:
    """The Gymnasium environment's keywords of the trial's condition."""
    c = spec.condition
    if any(
        getattr(c, name) is not None
        for name in ("max_joint_speed", "control_rate", "skin_friction", "added_mass")
    ):
        raise ExperimentError("ppo runs the default physics only (the environment's keywords)")
    return {
        "fluid_density": c.fluid_density,
        "joints": c.joints,
        "engine": c.engine,
        "drag_model": c.drag_model,
        "max_torque": c.max_torque,
        "steps": spec.steps,
    }


def run_ppo_trial(spec: TrialSpec, progress=None) -> dict:
    """Train PPO for the trial's budget; result.json (also returned) and generations.csv."""
    gym, sb3, torch, DummyVecEnv, VecNormalize = _imports()
    from fluid_sim_node.gym_env import ENV_ID

    from ..analysis.figures import trajectory_measures

    folder = Path(spec.folder)
    kwargs = env_kwargs(spec)
    if folder.exists():  # an interrupted trial: nothing of it is final
        print(
            f"fluidfish experiment: note: PPO trial {spec.index} was interrupted; it trains "
            "again from zero, to the same result",
            file=sys.stderr,
            flush=True,
        )
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    started = time.perf_counter()
    torch.set_num_threads(max(1, spec.threads))
    n = spec.population
    venv = VecNormalize(
        DummyVecEnv([lambda: gym.make(ENV_ID, **kwargs) for _ in range(n)]),
        gamma=PPO_SETTINGS["gamma"],
    )
    rows: list[dict] = []
    episodes: list[tuple[float, float]] = []  # (return, distance) of finished episodes

    returns = np.zeros(n)  # float64 sums of the raw rewards: the fitness to the bit

    class Rollouts(sb3.common.callbacks.BaseCallback):
        def _on_step(self) -> bool:
            returns[:] += venv.get_original_reward()
            for k in np.flatnonzero(self.locals["dones"]):
                episodes.append((float(returns[k]), float(self.locals["infos"][k]["distance"])))
                returns[k] = 0.0
            return True

        def _on_rollout_end(self) -> None:
            done, episodes[:] = list(episodes), []
            if not done:
                return
            f = np.array([r for r, _ in done])
            i = int(np.argmax(f))
            so_far = max([f[i]] + [r["best_fitness_so_far"] for r in rows[-1:]])
            rows.append(
                {
                    "generation": len(rows),
                    "evaluations": (rows[-1]["evaluations"] if rows else 0) + len(done),
                    "best_fitness": float(f[i]),
                    "mean_fitness": float(f.mean()),
                    "worst_fitness": float(f.min()),
                    "best_distance": done[i][1],
                    "best_fitness_so_far": float(so_far),
                    "diverged": 0,
                    "worker_faults": 0,
                }
            )
            if progress is not None:
                progress(spec, len(rows) - 1)

    model = sb3.PPO(
        "MlpPolicy",
        venv,
        n_steps=spec.steps,
        batch_size=n * spec.steps // PPO_SETTINGS["minibatches"],
        n_epochs=PPO_SETTINGS["n_epochs"],
        gamma=PPO_SETTINGS["gamma"],
        seed=spec.seed,
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=spec.generations * n * spec.steps, callback=Rollouts())
    with open(folder / "generations.csv", "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(COLUMNS)
        for r in rows:
            out.writerow([repr(r[c]) if isinstance(r[c], float) else r[c] for c in COLUMNS])
    model.save(folder / "ppo_policy.zip")
    venv.save(str(folder / "vecnormalize.pkl"))

    # The final fish: the deterministic policy, one episode of the single environment.
    env = gym.make(ENV_ID, **kwargs)
    obs, info = env.reset(seed=spec.seed)
    seen, ret, ended = [obs], 0.0, False
    while not ended:
        action, _ = model.predict(venv.normalize_obs(obs[None]), deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action[0])
        seen.append(obs)
        ret += reward
        ended = terminated or truncated
    env.close()
    venv.close()
    seen = np.array(seen)
    j = spec.condition.joints
    result = {
        "condition": asdict(spec.condition),
        "name": spec.condition.name,
        "trial": spec.index,
        "seed": spec.seed,
        "generations": spec.generations,
        "population": spec.population,
        "best_fitness": rows[-1]["best_fitness_so_far"],
        **trajectory_measures(
            seen[:, :j], seen[:, j:], SimConfig.time_step, float(info["distance"]), float(ret)
        ),
        "best_so_far": [r["best_fitness_so_far"] for r in rows],
        "evaluations": [r["evaluations"] for r in rows],
        "physics_version": PHYSICS_VERSION,
        "ppo": dict(PPO_SETTINGS, stable_baselines3=sb3.__version__, torch=torch.__version__),
    }
    write_trial_timing(folder, time.perf_counter() - started, False)
    atomic_json(folder / "result.json", result)
    return result
