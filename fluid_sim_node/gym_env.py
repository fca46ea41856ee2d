"""The fish as a Gymnasium environment: `gym.make("fluidfish/Swim-v0", **kwargs)`.

Registered when this module is imported, and when `fluid_sim_node` is imported after
gymnasium (so `gym.make("fluid_sim_node:fluidfish/Swim-v0")` works by Gymnasium's module form,
and `import gymnasium, fluid_sim_node` then `gym.make("fluidfish/Swim-v0")`). The nodes never
import gymnasium (it costs 0.4 s a process start).

One fish, one episode of `steps` control steps of the paper's task (`task.SwimTask` over a
world of either engine):

=============  ==============================================================================
keywords       the simulator's names and defaults: fluid_density, body_density, joints,
               engine, drag_model, substeps, max_torque, added_mass (engine mujoco); body (a
               URDF file's path or its text: the fish, its joints counted from it), steps
               (control steps an episode, default 300), render_mode (None; "rgb_array":
               `render()` gives the side view of the run's GIF, for
               `gymnasium.wrappers.RecordVideo`; "human": that view in a window, drawn at
               every reset and step at the control rate, which needs a display and pygame).
               Any other name, or a value the simulator refuses, fails at `make` in one line.
observation    every joint's angle (rad) then every joint's speed (rad/s), float64, the
               network's inputs: Box(-inf, inf, (2 n,)). The angles stay within the servo's
               reach in practice (|theta| < pi: no joint limit exists, the boxes are free to
               fold); the speeds within a few times the 12 rad/s motor cap.
action         each joint's target as a fraction of its range (1 = 30 degrees; a URDF body's
               joint its <limit upper>),
               Box(-1, 1, (n,)), float64; values beyond are clipped to it, as the servo clips
               an angle. The target of step t is held from t dt to (t + 1) dt.
reward         x(t + 1), the forward displacement of the centre of mass after the step (m), so
               that the undiscounted return is the paper's fitness (eq. 11) to the bit. It is
               not a function of the observation (the position and the time left are not
               in it): a learner with a critic wants the same return credited step by step,
               as PPO's trials get it (fluidfish_lab/experiment/ppo.py, credited_reward).
terminated     the fish's physics diverged (its state not finite, or faster than the runaway
               speed): reward 0 from then, info["diverged"] True.
truncated      the episode's `steps` are done.
info           distance x(t) (m), com_speed (the centre of mass's x speed, m/s), diverged.
=============  ==============================================================================

Seeding: the physics is deterministic and the start pose fixed, so `reset(seed=...)` changes
nothing of the episode; the seed seeds `np_random` (Gymnasium's convention) for a wrapper or
learner that wants randomness.
"""

from __future__ import annotations

import os
import warnings

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .config import SimConfig
from .engines import open_world
from .task import SwimTask

__all__ = ["ENV_ID", "KEYWORDS", "SwimEnv", "SwimVectorEnv", "register_envs"]

ENV_ID = "fluidfish/Swim-v0"


#: The simulator's settings the environment takes as keywords, with SimConfig's names, defaults
#: and checks (the rest of SimConfig stays at its defaults: the paper's fish and servo).
KEYWORDS = (
    "fluid_density",
    "body_density",
    "joints",
    "engine",
    "drag_model",
    "substeps",
    "max_torque",
    "added_mass",
)


def _sim_config(batch: int, steps, body=None, **physics) -> SimConfig:
    unknown = sorted(set(physics) - set(KEYWORDS))
    if unknown:
        raise TypeError(
            f"got an unexpected keyword argument {unknown[0]!r} (the environment takes "
            f"{', '.join(KEYWORDS)}, body, steps and render_mode)"
        )
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    if body is None:
        return SimConfig(**physics, batch_size=batch)
    text = _body_text(body)
    joints = physics.pop("joints", None)
    config = SimConfig(**physics, batch_size=batch).with_body(text)
    if joints is not None and joints != config.joints:
        raise ValueError(f"joints={joints} but the body has {config.joints} joints")
    return config


def _body_text(body) -> str:
    """The `body` keyword's URDF: its text, or the text of the file it names."""
    if isinstance(body, os.PathLike) or (
        isinstance(body, str) and not body.lstrip().startswith("<")
    ):
        try:
            return open(body).read()
        except OSError as exc:
            raise ValueError(f"body={str(body)!r}: {exc.strerror or exc}") from None
    if not isinstance(body, str):
        raise ValueError(f"body must be a URDF's text or a file's path, got {body!r}")
    return body


class SwimEnv(gym.Env):
    """One fish of the paper's task (module docstring)."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 60}

    def __init__(self, *, steps: int = 300, render_mode: str | None = None, **physics) -> None:
        """`physics`: any of KEYWORDS, SimConfig's fields of those names (default theirs)."""
        if render_mode not in (None, "rgb_array", "human"):
            raise ValueError(
                f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}"
            )
        if render_mode == "human":
            _check_display()
        self.sim = _sim_config(1, steps, **physics)
        self.steps, self.render_mode = steps, render_mode
        n = self.sim.joints
        self.observation_space = spaces.Box(-np.inf, np.inf, (2 * n,), np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float64)
        self._world = open_world(self.sim)
        self._limit = self._world.joint_upper  # each joint's range (the built-in's: 30 deg)
        self._task = SwimTask(self._world, steps)
        self._ended = True
        self._canvas = None
        self._window = None

    def _observation(self) -> np.ndarray:
        w = self._world
        return np.concatenate([w.joint_angles()[0], w.joint_velocities()[0]])

    def _info(self) -> dict:
        w = self._world
        return {
            "distance": float(w.forward_displacement()[0]),
            "com_speed": float(w.com_velocity()[0, 0]),
            "diverged": bool(w.diverged[0]),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._task.reset()
        self._ended = False
        if self.render_mode == "human":
            self._show()
        return self._observation(), self._info()

    def step(self, action):
        if self._ended:
            raise RuntimeError("the episode has ended (or not begun): call reset() first")
        a = np.asarray(action, dtype=np.float64).reshape(self.sim.joints)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"the action must be finite, got {a.tolist()}")
        x = self._task.step((np.clip(a, -1.0, 1.0) * self._limit)[None])
        terminated = bool(self._world.diverged[0])
        truncated = self._task.done and not terminated
        self._ended = terminated or truncated
        reward = 0.0 if terminated else float(x[0])
        if self.render_mode == "human":
            self._show()
        return self._observation(), reward, terminated, truncated, self._info()

    def render(self):
        """The side view the run's GIF draws (x forward, z up; the head orange), 480 x 240 RGB,
        following the fish: a window 0.6 m wide centred on its centre of mass. In "human" mode
        the window already shows it (drawn at every reset and step): None, as Gymnasium's."""
        if self.render_mode != "rgb_array":
            return None
        return self._frame()

    def _show(self) -> None:
        """The frame in the window (made at the first), at the control rate."""
        import pygame

        frame = self._frame()
        if self._window is None:
            pygame.display.init()
            self._window = pygame.display.set_mode(frame.shape[1::-1])
            pygame.display.set_caption(ENV_ID)
            self._clock = pygame.time.Clock()
        self._window.blit(pygame.surfarray.make_surface(frame.swapaxes(0, 1)), (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.metadata["render_fps"])

    def _frame(self) -> np.ndarray:
        if self._canvas is None:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            fig = Figure(figsize=(4.8, 2.4), dpi=100)
            ax = fig.add_axes((0.14, 0.2, 0.82, 0.7))
            ax.set(xlabel="x [m]", ylabel="z [m]", aspect="equal")
            lines = [
                ax.plot([], [], lw=5, color="tab:orange" if b == 0 else "tab:blue")[0]
                for b in range(self.sim.joints + 1)
            ]
            self._canvas = (FigureCanvasAgg(fig), ax, lines, ax.set_title("", fontsize=9))
        canvas, ax, lines, title = self._canvas
        w = self._world
        pos, q = w.body_positions()[0], w.body_orientations()[0]  # (B, 3), (B, 4) x, y, z, w
        x, y, z, s = q.T
        axis = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + z * s), 2 * (x * z - y * s)], 1)
        half = axis * (w.box_sizes[:, :1] / 2)
        for line, a, b in zip(lines, pos - half, pos + half):
            line.set_data([a[0], b[0]], [a[2], b[2]])
        cx, cz = w.com_position()[0, [0, 2]]
        ax.set(xlim=(cx - 0.3, cx + 0.3), ylim=(cz - 0.12, cz + 0.12))
        t, x_now = self._task.t * self.sim.time_step, w.forward_displacement()[0]
        title.set_text(f"t = {t:.2f} s, x = {x_now:.3f} m")
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        if self._window is not None:
            import pygame

            pygame.display.quit()
            self._window = None
        self._world.close()


def _check_display() -> None:
    """render_mode="human" needs pygame and a display (X11, Wayland, or SDL_VIDEODRIVER set,
    e.g. to "dummy"): said in one line at `make`, not at the first frame."""
    if not any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")):
        raise ValueError(
            "render_mode='human' needs a display (DISPLAY is not set): record frames with "
            "render_mode='rgb_array' and gymnasium.wrappers.RecordVideo instead"
        )
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        with warnings.catch_warnings():  # pygame 2.6's own use of setuptools' pkg_resources
            warnings.filterwarnings("ignore", message="pkg_resources is deprecated")
            import pygame  # noqa: F401
    except ImportError:
        raise ValueError(
            "render_mode='human' needs pygame (`make setup` installs it; or pip install "
            "pygame==2.6.1)"
        ) from None


class SwimVectorEnv(gym.vector.VectorEnv):
    """`num_envs` fish in one batch world of either engine, stepped together: the native vector
    environment (`gym.make_vec("fluidfish/Swim-v0", num_envs=N,
    vectorization_mode="vector_entry_point")`). Each fish is a `SwimEnv` of its own: its
    episode clock, its reward, its end; Gymnasium 1.x's next-step autoreset by default (the step
    after a fish's episode ended starts its next one: its action is ignored, it returns the start
    observation, reward 0, neither terminated nor truncated), the other fish going on. With
    `autoreset_mode="SameStep"` (or `gym.vector.AutoresetMode.SAME_STEP`) a fish whose episode
    ends starts the next in the same step, as stable-baselines3's vector envs do: the step
    returns its start observation, and its last observation and info in `info["final_obs"]`
    and `info["final_info"]` (masked by `info["_final_obs"]`, `info["_final_info"]`), as
    Gymnasium's own vector envs do in that mode. A fish moves in the batch as it does alone (no
    contacts, the same start), so every fish's episodes are the single environment's to the bit
    (tests/test_gym_env.py)."""

    metadata = {"render_modes": [], "autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        steps: int = 300,
        render_mode=None,
        autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        **physics,
    ) -> None:
        # (gym.make_vec passes the spec's limit; the env ends its episodes at `steps` itself)
        if max_episode_steps is not None and max_episode_steps < steps:
            raise ValueError(
                f"steps={steps} is longer than max_episode_steps={max_episode_steps}: give "
                f"both, gym.make_vec({ENV_ID!r}, steps={steps}, max_episode_steps={steps})"
            )
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError(f"render_mode must be None, got {render_mode!r}: no rendering yet")
        modes = (gym.vector.AutoresetMode.NEXT_STEP, gym.vector.AutoresetMode.SAME_STEP)
        mode = next((m for m in modes if autoreset_mode in (m, m.value)), None)
        if mode is None:
            raise ValueError(
                f"autoreset_mode must be 'NextStep' or 'SameStep', got {autoreset_mode!r}"
            )
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self._same_step = mode is gym.vector.AutoresetMode.SAME_STEP
        single = SwimEnv(steps=steps, **physics)  # checks every keyword the single env does
        single.close()
        self.sim = single.sim.with_(batch_size=num_envs)
        self.num_envs, self.steps = num_envs, steps
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = gym.vector.utils.batch_space(single.observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(single.action_space, num_envs)
        self._limit = single._limit
        self._world = open_world(self.sim)
        self._t = np.zeros(num_envs, dtype=int)
        self._restart = np.zeros(num_envs, dtype=bool)

    def _observation(self) -> np.ndarray:
        w = self._world
        return np.concatenate([w.joint_angles(), w.joint_velocities()], axis=1)

    def _info(self) -> dict:
        w = self._world
        info = {
            "distance": w.forward_displacement(),
            "com_speed": w.com_velocity()[:, 0].copy(),
            "diverged": w.diverged.copy(),
        }
        every = np.ones(self.num_envs, dtype=bool)
        return info | {f"_{k}": every for k in list(info)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._world.reset()
        self._t[:] = 0
        self._restart[:] = False
        return self._observation(), self._info()

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, self.sim.joints)
        if not np.all(np.isfinite(a)):
            raise ValueError("the actions must be finite")
        restart = self._restart.copy()
        targets = np.clip(a, -1.0, 1.0) * self._limit
        targets[restart] = 0.0
        w = self._world
        w.step(targets)
        w.restart(np.flatnonzero(restart))  # their episode starts over: as if not stepped
        self._t += 1
        self._t[restart] = 0
        x = w.forward_displacement()
        terminated = w.diverged.copy()
        truncated = (self._t >= self.steps) & ~terminated
        reward = np.where(terminated | restart, 0.0, x)
        ended = terminated | truncated
        if not self._same_step:
            self._restart = ended
            return self._observation(), reward, terminated, truncated, self._info()
        obs, info = self._observation(), self._info()
        if ended.any():
            final = {k: v for k, v in info.items() if not k.startswith("_")}
            last = {
                "final_obs": np.where(ended[:, None], obs, np.zeros_like(obs)),
                "final_info": {k: np.where(ended, v, np.zeros_like(v)) for k, v in final.items()}
                | {f"_{k}": ended.copy() for k in final},
                "_final_obs": ended.copy(),
                "_final_info": ended.copy(),
            }
            w.restart(np.flatnonzero(ended))  # the next episode starts now
            self._t[ended] = 0
            obs, info = self._observation(), self._info() | last
        return obs, reward, terminated, truncated, info

    def close_extras(self, **kwargs) -> None:
        self._world.close()


def register_envs() -> None:
    """Register `fluidfish/Swim-v0` (once), with its native vector environment."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="fluid_sim_node.gym_env:SwimEnv",
            vector_entry_point="fluid_sim_node.gym_env:SwimVectorEnv",
            # The paper's episode, the env's default `steps` (what RL libraries read): an env
            # made with a longer `steps` needs max_episode_steps too, else gymnasium's
            # TimeLimit ends it at 300 (gym.make(ENV_ID, steps=600, max_episode_steps=600)).
            max_episode_steps=300,
        )


register_envs()
