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
seed. The environments are the native vector environment's fish in one batch world
(`SwimVecEnv`: stable-baselines3's VecEnv over `SwimVectorEnv` in its same-step autoreset),
step for step what stable-baselines3's DummyVecEnv of as many single environments gives
(tests/test_ppo.py), at the batch world's speed. PPO learns from the credited reward
(`credited_reward`: the same return, each step credited with its own stroke), without which it
does not learn to swim at all. The trial's final fish is the deterministic
policy (the mean action) after training, so its result's distance is that policy's;
`best_fitness` is the best training episode's return, which a stochastic policy swam once. An
interrupted PPO trial starts again from zero (torch's optimiser state is not replayed as the
GA's evaluations are), to the same result.
"""

from __future__ import annotations

import csv
import shutil
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from evolution_node.results import COLUMNS
from fluid_sim_node.config import PHYSICS_VERSION, SimConfig

from ..grid import PPO_SETTINGS, ExperimentError, TrialSpec
from .plan import atomic_json, write_trial_timing

__all__ = [
    "run_ppo_trial",
    "PPO_SETTINGS",
    "REWARDS",
    "credited_reward",
    "speed_reward",
    "swim_vec_env",
]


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


def swim_vec_env(num_envs: int, **kwargs):
    """`num_envs` fish of `fluidfish/Swim-v0` (its keywords) in one batch world, as a
    stable-baselines3 VecEnv: what `DummyVecEnv([gym.make(ENV_ID, **kwargs)] * num_envs)` gives,
    step for step (float32 rewards, `terminal_observation`, `TimeLimit.truncated`, the single
    environment's info), plus Monitor's `episode` (r: the episode's return summed in float64,
    the fitness to the bit; l: its length; t: seconds since the start) in a finished episode's
    info."""
    gym, _, _, _, _ = _imports()
    from stable_baselines3.common.vec_env import VecEnv

    from fluid_sim_node.gym_env import ENV_ID

    class SwimVecEnv(VecEnv):
        def __init__(self) -> None:
            self.fish = gym.make_vec(
                ENV_ID,
                num_envs=num_envs,
                vectorization_mode="vector_entry_point",
                autoreset_mode="SameStep",
                **kwargs,
            )
            u = self.fish.unwrapped
            super().__init__(num_envs, u.single_observation_space, u.single_action_space)
            self._dtype = u.single_observation_space.dtype
            self._actions = None
            self._returns = np.zeros(num_envs)
            self._lengths = np.zeros(num_envs, dtype=int)
            self._started = time.perf_counter()

        def reset(self):
            seed = self._seeds[0]
            obs, info = self.fish.reset(seed=seed)
            self.reset_infos = [self._one(info, k) for k in range(self.num_envs)]
            self._reset_seeds()
            self._reset_options()
            self._returns[:], self._lengths[:] = 0.0, 0
            return obs.astype(self._dtype)

        @staticmethod
        def _one(info: dict, k: int) -> dict:
            return {
                "distance": float(info["distance"][k]),
                "com_speed": float(info["com_speed"][k]),
                "diverged": bool(info["diverged"][k]),
            }

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = actions

        def step_wait(self):
            if self._actions is None:
                raise RuntimeError("step_wait() without step_async(actions) first")
            actions, self._actions = self._actions, None
            obs, reward, terminated, truncated, info = self.fish.step(actions)
            dones = terminated | truncated
            self._returns += reward
            self._lengths += 1
            infos = [
                self._finished(info, k, bool(truncated[k] and not terminated[k]))
                if dones[k]
                else self._one(info, k) | {"TimeLimit.truncated": False}
                for k in range(self.num_envs)
            ]
            return obs.astype(self._dtype), reward.astype(np.float32), dones, infos

        def _finished(self, info: dict, k: int, truncated: bool) -> dict:
            """Fish k's info at the end of its episode (the next one began in the same step:
            its reset info kept for `reset_infos`), with Monitor's `episode`."""
            one = self._one(info["final_info"], k)
            one["TimeLimit.truncated"] = truncated
            one["terminal_observation"] = info["final_obs"][k].astype(self._dtype)
            one["episode"] = {
                "r": float(self._returns[k]),
                "l": int(self._lengths[k]),
                "t": round(time.perf_counter() - self._started, 6),
            }
            self.reset_infos[k] = self._one(info, k)
            self._returns[k], self._lengths[k] = 0.0, 0
            return one

        def close(self) -> None:
            self.fish.close()

        def get_attr(self, attr_name: str, indices=None) -> list:
            return [getattr(self.fish.unwrapped, attr_name)] * len(self._indices(indices))

        def set_attr(self, attr_name: str, value, indices=None) -> None:
            raise AttributeError(f"the fish of one batch world share {attr_name}: not settable")

        def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list:
            raise AttributeError(f"the fish of one batch world have no method {method_name} each")

        def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
            return [False] * len(self._indices(indices))

        def _indices(self, indices) -> list[int]:
            if indices is None:
                return list(range(self.num_envs))
            return [indices] if isinstance(indices, int) else list(indices)

    return SwimVecEnv()


def credited_reward(venv, steps: int):
    """`venv` (a stable-baselines3 VecEnv of the fish) with each step's reward x(t + 1)
    replaced by the change of Phi_t = (the return so far) + (steps - t) x(t), what the episode
    would still return if the fish stayed where it is: (steps - t)(x(t + 1) - x(t)) while it
    swims, -(steps - t) x(t) when it diverges (its last reward is 0). Phi_0 = 0 and Phi at the
    end is the return, so an episode's undiscounted return is still its fitness (to rounding);
    but a step is credited with what its own stroke earned. The environment's reward credits a
    step with the position, which every earlier step made and which the observation (joint
    angles and speeds) does not hold: a critic cannot predict such a return, and PPO on it does
    not learn to swim (docs/gymnasium.md). The `episode` entry keeps the
    environment's own return, the fitness to the bit."""
    return _reshaped(venv, steps, lambda left: left)


def speed_reward(venv, steps: int):
    """`venv` with each step's reward the step's forward speed times dt, x(t + 1) - x(t)
    (-x(t) when the fish diverges): Swimmer's reward, whose return is the final distance, not
    the fitness. Only for the comparison of PPO's rewards (`tools/ppo_rewards.py`)."""
    return _reshaped(venv, steps, lambda left: np.ones_like(left))


def _reshaped(venv, steps: int, weight):
    """`venv` with the reward weight(steps - t) (x(t + 1) - x(t)), -weight(steps - t) x(t) at
    a divergence (a diverged fish's position counts as 0 from then on)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class Reshaped(VecEnvWrapper):
        def reset(self):
            self._t = np.zeros(self.num_envs, dtype=int)
            self._x = np.zeros(self.num_envs)
            return self.venv.reset()

        def step_wait(self):
            obs, reward, dones, infos = self.venv.step_wait()
            x = np.array([info["distance"] for info in infos])
            diverged = np.array([info["diverged"] for info in infos])
            w = weight(steps - self._t)
            shaped = np.where(diverged, -w * self._x, w * (x - self._x))
            self._t += 1
            self._x = x
            self._t[dones], self._x[dones] = 0, 0.0
            return obs, shaped.astype(reward.dtype), dones, infos

    return Reshaped(venv)


#: PPO's rewards (`run_ppo_trial`'s `reward`): the credited one (PPO_SETTINGS, the experiment's),
#: the environment's own (the position x(t + 1)) and Swimmer's speed.
REWARDS = {
    "credited": credited_reward,
    "position": lambda venv, steps: venv,
    "speed": speed_reward,
}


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


def run_ppo_trial(spec: TrialSpec, progress=None, reward: str = PPO_SETTINGS["reward"]) -> dict:
    """Train PPO for the trial's budget; result.json (also returned) and generations.csv.
    `reward`: which of REWARDS PPO learns from (the experiment's is PPO_SETTINGS'); the
    result's `ppo` records it."""
    if reward not in REWARDS:
        raise ExperimentError(f"unknown PPO reward {reward!r}: one of {', '.join(REWARDS)}")
    gym, sb3, torch, _, VecNormalize = _imports()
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
        REWARDS[reward](swim_vec_env(n, **kwargs), spec.steps), gamma=PPO_SETTINGS["gamma"]
    )
    rows: list[dict] = []
    episodes: list[tuple[float, float]] = []  # (return, distance) of finished episodes

    class Rollouts(sb3.common.callbacks.BaseCallback):
        def _on_step(self) -> bool:
            for k in np.flatnonzero(self.locals["dones"]):
                info = self.locals["infos"][k]  # the return: float64 sums, the fitness exactly
                episodes.append((info["episode"]["r"], info["distance"]))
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
        "ppo": dict(
            PPO_SETTINGS, reward=reward, stable_baselines3=sb3.__version__, torch=torch.__version__
        ),
    }
    write_trial_timing(folder, time.perf_counter() - started, False)
    atomic_json(folder / "result.json", result)
    return result
