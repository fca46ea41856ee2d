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
from fluidfish_lab.grid import Condition, TrialSpec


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


def _single_envs(n, steps, runaway):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    def one():
        env = gym.make("fluidfish/Swim-v0", engine="mujoco", steps=steps)
        w = env.unwrapped._world
        w.config = w.config.with_(runaway_speed=runaway)
        return Monitor(env)

    return DummyVecEnv([one] * n)


def _batch_envs(n, steps, runaway):
    from fluidfish_lab.experiment.ppo import swim_vec_env

    venv = swim_vec_env(n, engine="mujoco", steps=steps)
    w = venv.fish.unwrapped._world
    w.config = w.config.with_(runaway_speed=runaway)
    return venv


def test_the_batch_world_as_a_vecenv_is_dummyvecenv_of_single_envs_step_for_step():
    """Random actions (beyond the bounds too), four fish, episodes of 25 steps and a runaway
    speed that ends some early: observations, float32 rewards, dones, the single environment's
    info, `terminal_observation` and `TimeLimit.truncated` are DummyVecEnv's to the bit, and
    the `episode` entry is Monitor's (which rounds the return to 6 decimals)."""
    single, batch = _single_envs(4, 25, 0.08), _batch_envs(4, 25, 0.08)
    rng = np.random.default_rng(3)
    a, b = single.reset(), batch.reset()
    assert a.dtype == b.dtype and np.array_equal(a, b)
    ended = {"terminated": 0, "truncated": 0}
    for _ in range(80):
        actions = rng.uniform(-1.5, 1.5, (4, 2))
        single.step_async(actions)
        batch.step_async(actions)
        (oa, ra, da, ia), (ob, rb, db, ib) = single.step_wait(), batch.step_wait()
        assert np.array_equal(oa, ob) and ra.dtype == rb.dtype and np.array_equal(ra, rb)
        assert np.array_equal(da, db)
        for x, y in zip(ia, ib):
            episode_a, episode_b = x.pop("episode", None), y.pop("episode", None)
            terminal_a, terminal_b = (
                x.pop("terminal_observation", 0),
                y.pop("terminal_observation", 0),
            )
            assert x == y and np.array_equal(terminal_a, terminal_b)
            assert (episode_a is None) == (episode_b is None)
            if episode_a is not None:
                assert round(episode_b["r"], 6) == episode_a["r"]
                assert episode_b["l"] == episode_a["l"]
                ended["truncated" if x["TimeLimit.truncated"] else "terminated"] += 1
    assert ended["terminated"] and ended["truncated"]  # both ends were seen
    assert (
        batch.get_attr("render_mode") == [None] * 4 and batch.env_is_wrapped(object) == [False] * 4
    )
    single.close()
    batch.close()


def test_ppo_trains_the_same_policy_on_the_batch_world_as_on_single_envs():
    """Two rollouts of PPO (seeded) through VecNormalize: every weight of the policy trained on
    the batch world equals the one trained on DummyVecEnv of single environments."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    weights = []
    for envs in (_single_envs(4, 30, 1e9), _batch_envs(4, 30, 1e9)):
        venv = VecNormalize(envs, gamma=0.9999)
        model = PPO("MlpPolicy", venv, n_steps=30, batch_size=40, seed=5, device="cpu")
        model.learn(total_timesteps=240)
        weights.append([p.detach().numpy().copy() for p in model.policy.parameters()])
        venv.close()
    assert len(weights[0]) == len(weights[1])
    assert all(np.array_equal(x, y) for x, y in zip(*weights))


def _ppo_trial(folder, generations=2):
    from fluidfish_lab.experiment.ppo import run_ppo_trial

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


@pytest.mark.parametrize("reward", ["credited", "speed"])
def test_the_reshaped_rewards_credit_each_step_with_its_stroke(reward):
    """Random actions, a runaway speed that ends some episodes early. The credited reward: a
    step's is (steps - t)(x(t+1) - x(t)), worked out from the positions the environment
    reports, and an episode's sum to its fitness (the environment's return, Monitor's
    `episode`) to rounding, diverged ones included. Swimmer's speed reward, for the comparison
    of PPO's rewards: a step's is x(t+1) - x(t), an episode's sum to the final distance, 0 for
    a fish that diverged (its position counts as 0)."""
    from fluidfish_lab.experiment.ppo import REWARDS

    steps = 25
    venv = REWARDS[reward](_batch_envs(4, steps, 0.08), steps)
    rng = np.random.default_rng(8)
    venv.reset()
    sums, x, t = np.zeros(4), np.zeros(4), np.zeros(4, dtype=int)
    seen = {"diverged": 0, "whole": 0}
    for _ in range(120):
        venv.step_async(rng.uniform(-1.5, 1.5, (4, 2)))
        _, shaped, dones, infos = venv.step_wait()
        shaped = shaped.astype(np.float64)
        for k, info in enumerate(infos):
            if not info["diverged"]:
                weight = steps - t[k] if reward == "credited" else 1
                want = weight * (info["distance"] - x[k])
                assert shaped[k] == pytest.approx(want, rel=1e-6, abs=1e-9)
            sums[k] += shaped[k]
            x[k], t[k] = info["distance"], t[k] + 1
            if dones[k]:
                if reward == "credited":
                    want = info["episode"]["r"]
                else:
                    want = 0.0 if info["diverged"] else info["distance"]
                assert sums[k] == pytest.approx(want, rel=1e-5, abs=1e-5)
                seen["diverged" if info["diverged"] else "whole"] += 1
                sums[k], x[k], t[k] = 0.0, 0.0, 0
    assert seen["diverged"] and seen["whole"]
    venv.close()


def test_an_unknown_ppo_reward_is_refused_in_one_line(tmp_path):
    from fluidfish_lab.experiment.ppo import run_ppo_trial
    from fluidfish_lab.grid import Condition, ExperimentError, TrialSpec

    spec = TrialSpec(str(tmp_path / "t"), Condition(998.2, 2, "ppo", engine="mujoco"), 0, 1, 1, 2)
    with pytest.raises(
        ExperimentError, match=r"^unknown PPO reward 'distance': one of credited, position, speed$"
    ):
        run_ppo_trial(spec, reward="distance")
    assert not (tmp_path / "t").exists()
