"""PPO (stable-baselines3) on the fish: its checker on the environment, and a PPO trial of the
optimisers experiment, whose saved policy swims again exactly what its result.json says.

stable-baselines3 pulls torch, about 3 GB of wheels from the package registry, so it is an
optional extra (`make rl-setup`), not part of `make setup`: without it these tests are skipped,
saying so; the environment's own tests (test_gym_env.py) need only gymnasium."""

from __future__ import annotations

import csv
import json
import warnings

import numpy as np
import pytest

pytest.importorskip(
    "stable_baselines3", reason="stable-baselines3 is not installed (make rl-setup: torch, 3 GB)"
)

import gymnasium as gym

import fluid_sim_node.gym_env  # noqa: F401  (registers fluidfish/Swim-v0)
from evolution_node.grid import Condition, TrialSpec


@pytest.mark.parametrize("engine", ["pybullet", "mujoco"])
def test_stable_baselines3s_checker_passes_with_one_remark(engine):
    """Its only remark: the float64 action space, kept so that a genome's network through the
    environment scores the evaluator's fitness to the bit (test_gym_env.py)."""
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("fluidfish/Swim-v0", engine=engine, steps=30)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        check_env(env.unwrapped, warn=True)
    remarks = {str(w.message) for w in seen}
    assert remarks <= {
        "Your action space has dtype float64, we recommend using np.float32 to avoid cast errors."
    }, remarks
    env.close()


def _ppo_trial(folder, generations=2):
    from evolution_node.experiment.ppo import run_ppo_trial

    spec = TrialSpec(
        str(folder), Condition(998.2, 2, "ppo", engine="mujoco"), 0, 5, generations, 4, steps=40
    )
    return spec, run_ppo_trial(spec)


def test_a_ppo_trial_keeps_the_budget_and_its_saved_policy_swims_its_result_again(tmp_path):
    """Two rollouts of 4 environments x 40 steps: generations.csv has a row of 4 episodes per
    rollout whose best-so-far is the running maximum of the rollouts' best returns; the saved
    policy and normalisation, loaded by stable-baselines3 into a fresh environment, swim the
    final distance and return of result.json bit for bit; the same seed trains the same policy."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    spec, result = _ppo_trial(tmp_path / "a")
    folder = tmp_path / "a"
    with open(folder / "generations.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["evaluations"]) for r in rows] == [4, 8]
    best = [float(r["best_fitness"]) for r in rows]
    assert [float(r["best_fitness_so_far"]) for r in rows] == list(np.maximum.accumulate(best))
    assert result["best_so_far"] == [float(r["best_fitness_so_far"]) for r in rows]
    for r in rows:
        assert float(r["worst_fitness"]) <= float(r["mean_fitness"]) <= float(r["best_fitness"])

    env = gym.make("fluidfish/Swim-v0", engine="mujoco", steps=40)
    norm = VecNormalize.load(
        str(folder / "vecnormalize.pkl"),
        DummyVecEnv([lambda: gym.make("fluidfish/Swim-v0", engine="mujoco", steps=40)]),
    )
    model = PPO.load(folder / "ppo_policy.zip", device="cpu")
    obs, info = env.reset()
    ret, ended = 0.0, False
    while not ended:
        action, _ = model.predict(norm.normalize_obs(obs[None]), deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action[0])
        ret += reward
        ended = terminated or truncated
    assert info["distance"] == result["distance"] and ret == result["fitness"]

    _, again = _ppo_trial(tmp_path / "b")
    assert again == result  # the wall time is in timing.json, not in the result
    assert json.loads((folder / "result.json").read_text())["distance"] == result["distance"]
