"""The fish as a Gymnasium environment (fluid_sim_node/gym_env.py): Gymnasium's own checker on
both engines, the return equal to `fluidfish episode --gait`'s fitness and to the evaluator's
fitness of a genome to the bit, the make-time refusals in one line, the registration forms."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fluid_sim_node.gym_env  # noqa: F401  (registers fluidfish/Swim-v0)
from controller_node import GenomeLayout, Network, parse_gait
from evolution_node import Evaluator
from fluid_sim_node import SimConfig

FLUIDFISH = Path(sys.prefix) / "bin" / "fluidfish"
BODIES = Path(__file__).resolve().parents[1] / "bodies"


def episode_return(env, policy) -> tuple[float, int, dict]:
    """The undiscounted return of one episode, summed reward by reward from 0.0."""
    obs, info = env.reset(seed=0)
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs, steps))
        total += reward
        steps += 1
        done = terminated or truncated
    return total, steps, info


@pytest.mark.parametrize("engine", ["pybullet", "mujoco"])
def test_gymnasiums_checker_passes_on_both_engines(engine, monkeypatch):
    """Its only remarks are the observation Box's infinite bounds, which are the truth: no joint
    has a limit, and the fluid can spin a joint past the motor's cap. (It makes the env in every
    render mode, "human" too: SDL's dummy display stands in for a screen.)"""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = gym.make("fluidfish/Swim-v0", engine=engine, steps=40)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    remarks = {str(w.message) for w in seen}
    assert all("infinity" in r for r in remarks), remarks
    assert env.observation_space.shape == (4,) and env.action_space.shape == (2,)
    env.close()


@pytest.mark.parametrize(
    "gait, joints, density, engine, added_mass",
    [
        ("sine:2:45", 3, 1.2, "pybullet", 0.0),
        ("stroke:2:3", 2, 998.2, "pybullet", 0.0),
        ("sine:1.5:60:20", 2, 400.0, "mujoco", 0.0),  # an amplitude below the limit
        ("stroke:3:0.5:45", 5, 998.2, "mujoco", 0.0),  # above it: clipped, like the servo's
        ("sine:2:30", 2, 998.2, "mujoco", 1.0),  # with the plates' added mass
    ],
)
def test_an_open_loop_gait_through_the_env_returns_fluidfish_episodes_fitness(
    gait, joints, density, engine, added_mass
):
    p = subprocess.run(
        [
            str(FLUIDFISH), "episode", "--gait", gait, "--joints", str(joints),
            "--fluid-density", str(density), "--engine", engine, "--steps", "120",
            "--added-mass", str(added_mass),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    want = json.loads(p.stdout)
    env = gym.make(
        "fluidfish/Swim-v0",
        joints=joints,
        fluid_density=density,
        engine=engine,
        steps=120,
        added_mass=added_mass,
    )
    g = parse_gait(gait, joints, env.unwrapped.sim.time_step)
    total, steps, info = episode_return(env, lambda obs, k: g.actions(k * g.dt))
    assert steps == 120 and total == want["fitness"] and info["distance"] == want["distance"]
    env.close()


@pytest.mark.parametrize("engine", ["pybullet", "mujoco"])
def test_a_urdf_body_through_the_env_returns_fluidfish_episodes_fitness(engine):
    """body=: the env's fish is the URDF's (its joints counted from it: 3 for the long-tailed
    fish), the return of a gait the fitness `fluidfish episode --body` gives it, bit for bit."""
    body = BODIES / "long_tail_fish.urdf"
    p = subprocess.run(
        [str(FLUIDFISH), "episode", "--gait", "sine:2:60:25", "--body", str(body),
         "--engine", engine, "--steps", "120"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    want = json.loads(p.stdout)
    env = gym.make("fluidfish/Swim-v0", body=str(body), engine=engine, steps=120)
    assert (
        env.action_space.shape == (3,) and env.unwrapped._world.joint_names[-1] == "back_to_tail"
    )
    g = parse_gait("sine:2:60:25", 3, env.unwrapped.sim.time_step)
    total, steps, info = episode_return(env, lambda obs, k: g.actions(k * g.dt))
    assert total == want["fitness"] and info["distance"] == want["distance"] > 0.03
    env.close()


def test_a_genomes_network_through_the_env_returns_the_evaluators_fitness_bit_for_bit():
    """The observation is the network's input (angles, then speeds), the action its output as a
    fraction of the limit (`Network.actions`): the same fish, step for step."""
    genome = GenomeLayout(2).random(np.random.default_rng(11))
    net = Network(2, genome[None])
    with Evaluator(SimConfig(fluid_density=1.2, batch_size=1), steps=150) as ev:
        want = ev.evaluate(genome[None])
    env = gym.make("fluidfish/Swim-v0", fluid_density=1.2, steps=150)
    total, steps, info = episode_return(
        env, lambda obs, k: net.actions(obs[None, :2], obs[None, 2:])[0]
    )
    assert total == want.fitness[0] and info["distance"] == want.distance[0]
    again, _, _ = episode_return(env, lambda obs, k: net.actions(obs[None, :2], obs[None, 2:])[0])
    assert again == total  # reset gives the same episode (deterministic physics)
    env.close()


def test_a_diverging_fish_terminates_and_the_episode_length_truncates():
    env = gym.make("fluidfish/Swim-v0", steps=30)
    total, steps, info = episode_return(env, lambda obs, k: np.ones(2))
    assert steps == 30 and not info["diverged"]
    env.close()
    env = gym.make("fluidfish/Swim-v0", steps=300, fluid_density=1.2, body_density=998.2)
    env.unwrapped._world.config = env.unwrapped.sim.with_(runaway_speed=0.05)  # (the limit)
    obs, _ = env.reset()
    for k in range(300):
        obs, reward, terminated, truncated, info = env.step(np.ones(2) * (-1) ** (k // 10))
        if terminated:
            break
    assert terminated and not truncated and info["diverged"] and reward == 0.0
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(2))
    env.close()


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"fluid_density": -1}, "fluid_density must be in"),
        ({"joints": 0}, "joints must be in"),
        ({"engine": "bullet"}, "engine"),
        ({"steps": 0}, "steps must be a positive integer"),
        ({"colour": "red"}, "unexpected keyword argument 'colour'"),
        ({"render_mode": "ansi"}, "render_mode must be None, 'rgb_array' or 'human'"),
        ({"added_mass": 1.0}, "added_mass needs engine mujoco"),
        ({"body": "no/such.urdf"}, "body='no/such.urdf': No such file or directory"),
        ({"body": "<robot/>"}, "robot_description: the URDF has no <link>"),
        ({"body": str(BODIES / "long_tail_fish.urdf"), "joints": 2}, "the body has 3 joints"),
    ],
)
def test_a_bad_keyword_is_refused_at_make_in_one_line(kwargs, words):
    import warnings

    with pytest.raises((ValueError, TypeError)) as e, warnings.catch_warnings():
        # gym.make warns of a render mode the env's metadata lacks before the env refuses it
        warnings.filterwarnings("ignore", ".*environment is being initialised with render_mode")
        gym.make("fluidfish/Swim-v0", **kwargs)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_the_module_form_registers_the_env_and_the_nodes_never_load_gymnasium():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('fluid_sim_node:fluidfish/Swim-v0', joints=3)\n"
        "print(env.reset(seed=1)[0].shape, env.spec.id)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["(6,)", "fluidfish/Swim-v0"]
    code = (
        "import sys, fluid_sim_node; fluid_sim_node.SimConfig; print('gymnasium' in sys.modules)"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.stdout.strip() == "False"


def _episodes_of_the_vector_env(engine: str, specs, steps: int, calls: int, runaway=None):
    """Every fish's episodes (lists of (reward, observation)) over `calls` vector steps, each
    fish playing its gait from its own episode's start."""
    venv = gym.make_vec(
        "fluidfish/Swim-v0",
        num_envs=len(specs),
        vectorization_mode="vector_entry_point",
        engine=engine,
        steps=steps,
    )
    if runaway is not None:
        w = venv.unwrapped._world
        w.config = w.config.with_(runaway_speed=runaway)
    dt = venv.unwrapped.sim.time_step
    gaits = [parse_gait(s, 2, dt) for s in specs]
    obs, _ = venv.reset(seed=0)
    clock = np.zeros(len(specs), dtype=int)
    episodes = [[[]] for _ in specs]
    restarting = np.zeros(len(specs), dtype=bool)
    for _ in range(calls):
        actions = np.stack([g.actions(k * dt) for g, k in zip(gaits, clock)])
        obs, reward, terminated, truncated, info = venv.step(actions)
        for i in range(len(specs)):
            if restarting[i]:  # the autoreset step: the start again, nothing else
                assert reward[i] == 0.0 and not (terminated[i] or truncated[i])
                assert not obs[i].any() and info["distance"][i] == 0.0
                episodes[i].append([])
            else:
                episodes[i][-1].append((reward[i], obs[i].copy(), terminated[i]))
        clock = np.where(restarting, 0, clock + 1)
        restarting = terminated | truncated
    venv.close()
    return episodes


def _episode_of_the_single_env(engine, spec, steps, runaway=None):
    env = gym.make("fluidfish/Swim-v0", engine=engine, steps=steps)
    if runaway is not None:
        w = env.unwrapped._world
        w.config = w.config.with_(runaway_speed=runaway)
    g = parse_gait(spec, 2, env.unwrapped.sim.time_step)
    env.reset(seed=0)
    out, done, k = [], False, 0
    while not done:
        obs, reward, terminated, truncated, _ = env.step(g.actions(k * g.dt))
        out.append((reward, obs.copy(), terminated))
        done, k = terminated or truncated, k + 1
    env.close()
    return out


def _same(a, b) -> bool:
    return len(a) == len(b) and all(
        ra == rb and np.array_equal(oa, ob) and ta == tb
        for (ra, oa, ta), (rb, ob, tb) in zip(a, b)
    )


@pytest.mark.parametrize("engine", ["pybullet", "mujoco"])
def test_the_vector_env_is_n_single_envs_bit_for_bit_autoreset_included(engine):
    """Three fish: episodes truncated together, then, with a runaway speed that two of the gaits
    exceed early (terminated, restarted at once while the third goes on), episodes out of phase:
    every complete episode of every fish is the single environment's, to the bit."""
    specs = ("sine:1:45:10", "stroke:3:0.5:90", "sine:2:45")
    episodes = _episodes_of_the_vector_env(engine, specs, 15, 31)
    for spec, eps in zip(specs, episodes):
        single = _episode_of_the_single_env(engine, spec, 15)
        assert len(eps) == 2 and _same(eps[0], single) and _same(eps[1], single)
    episodes = _episodes_of_the_vector_env(engine, specs, 40, 95, runaway=0.06)
    lengths = []
    for spec, eps in zip(specs, episodes):
        single = _episode_of_the_single_env(engine, spec, 40, runaway=0.06)
        complete = eps[:-1]
        assert complete and all(_same(e, single) for e in complete)
        lengths.append(len(single))
    assert lengths[0] == 40 and lengths[1] < 40 and lengths[2] < 40 and lengths[1] != lengths[2]


def test_rgb_array_frames_show_the_fish_head_first_and_moving():
    """render_mode="rgb_array": the side view (head orange, towards +x at the start), a frame a
    step through Gymnasium's own frame wrapper (RenderCollection; RecordVideo writes the same
    frames to a file where moviepy is installed)."""
    from gymnasium.wrappers import RenderCollection

    env = RenderCollection(gym.make("fluidfish/Swim-v0", render_mode="rgb_array", steps=30))
    env.reset()
    g = parse_gait("sine:2:45", 2, 1 / 60)
    for k in range(30):
        env.step(g.actions(k * g.dt))
    frames = env.render()
    assert len(frames) == 31 and frames[0].shape == (240, 480, 3) and frames[0].dtype == np.uint8
    first = frames[0].astype(int)
    orange = (
        (first[..., 0] > 200)
        & (first[..., 1] > 100)
        & (first[..., 1] < 160)
        & (first[..., 2] < 80)
    )
    blue = (first[..., 2] > 150) & (first[..., 0] < 80)
    assert orange.sum() > 50 and blue.sum() > 100
    assert np.nonzero(orange)[1].mean() > np.nonzero(blue)[1].mean()  # the head is ahead (+x)
    assert (frames[-1] != frames[0]).any(axis=2).mean() > 0.01  # it moved
    env.close()


def test_human_mode_shows_the_rgb_frames_in_a_window_and_needs_a_display(monkeypatch):
    """render_mode="human": a pygame window (SDL's dummy video driver here, the same surface a
    display would show) holds, after every reset and step, the frame rgb_array gives at that
    step; render() returns None, as Gymnasium's human mode does. Without a display it is
    refused at `make`, in one line."""
    import pygame

    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(ValueError, match=r"^render_mode='human' needs a display") as e:
        gym.make("fluidfish/Swim-v0", render_mode="human")
    assert "\n" not in str(e.value)
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    human = gym.make("fluidfish/Swim-v0", render_mode="human", steps=5)
    frames = gym.make("fluidfish/Swim-v0", render_mode="rgb_array", steps=5)
    g = parse_gait("sine:2:45", 2, 1 / 60)
    human.reset()
    frames.reset()
    shown = [pygame.surfarray.array3d(pygame.display.get_surface()).swapaxes(0, 1)]
    wanted = [frames.render()]
    for k in range(5):
        human.step(g.actions(k * g.dt))
        frames.step(g.actions(k * g.dt))
        shown.append(pygame.surfarray.array3d(pygame.display.get_surface()).swapaxes(0, 1))
        wanted.append(frames.render())
    assert human.render() is None
    assert all(np.array_equal(a, b) for a, b in zip(shown, wanted))
    assert not np.array_equal(shown[0], shown[-1])  # it moved
    human.close()
    assert pygame.display.get_surface() is None  # the window closes with the env
    frames.close()


@pytest.mark.parametrize("engine", ["pybullet", "mujoco"])
def test_the_same_step_autoreset_starts_the_next_episode_at_once_with_the_last_kept(engine):
    """`autoreset_mode="SameStep"` (stable-baselines3's way): every call steps every fish; a
    fish whose episode ends returns its start observation at once, its last observation and info
    in final_obs and final_info; its episodes are still the single environment's to the bit."""
    specs = ("sine:1:45:10", "stroke:3:0.5:90", "sine:2:45")
    venv = gym.make_vec(
        "fluidfish/Swim-v0",
        num_envs=len(specs),
        vectorization_mode="vector_entry_point",
        autoreset_mode="SameStep",
        engine=engine,
        steps=40,
    )
    assert venv.metadata["autoreset_mode"] is gym.vector.AutoresetMode.SAME_STEP
    w = venv.unwrapped._world
    w.config = w.config.with_(runaway_speed=0.06)
    dt = venv.unwrapped.sim.time_step
    gaits = [parse_gait(s, 2, dt) for s in specs]
    venv.reset(seed=0)
    clock = np.zeros(len(specs), dtype=int)
    episodes, ended_at = [[[]] for _ in specs], [[] for _ in specs]
    for _ in range(95):
        actions = np.stack([g.actions(k * dt) for g, k in zip(gaits, clock)])
        obs, reward, terminated, truncated, info = venv.step(actions)
        ended = terminated | truncated
        for i in range(len(specs)):
            last = info["final_obs"][i] if ended[i] else obs[i]
            episodes[i][-1].append((reward[i], last.copy(), terminated[i]))
            if ended[i]:
                assert info["_final_obs"][i] and info["final_info"]["_distance"][i]
                assert not obs[i].any() and info["distance"][i] == 0.0  # the start, at once
                ended_at[i].append(info["final_info"]["distance"][i])
                episodes[i].append([])
        if not ended.any():
            assert "final_obs" not in info
        clock = np.where(ended, 0, clock + 1)
    venv.close()
    for spec, eps, ends in zip(specs, episodes, ended_at):
        single = _episode_of_the_single_env(engine, spec, 40, runaway=0.06)
        complete = eps[:-1]
        assert complete and all(_same(e, single) for e in complete)
        assert len(ends) == len(complete)
        for e, end in zip(complete, ends):  # a truncated episode's last reward is x at its end
            assert e[-1][2] or e[-1][0] == end
    assert len(episodes[1][0]) < 40 and len(episodes[0][0]) == 40


def test_the_vector_env_refuses_an_autoreset_mode_it_does_not_have_in_one_line():
    with pytest.raises(ValueError, match=r"^autoreset_mode must be 'NextStep' or 'SameStep', got"):
        gym.make_vec(
            "fluidfish/Swim-v0",
            num_envs=2,
            vectorization_mode="vector_entry_point",
            autoreset_mode="Disabled",
        )


def test_the_spec_states_the_papers_episode_and_a_longer_one_needs_its_limit():
    env = gym.make("fluidfish/Swim-v0")
    assert env.spec.max_episode_steps == 300
    env.close()
    with pytest.raises(ValueError, match="longer than max_episode_steps=300: give both"):
        gym.make_vec("fluidfish/Swim-v0", 2, vectorization_mode="vector_entry_point", steps=400)
    env = gym.make("fluidfish/Swim-v0", steps=400, max_episode_steps=400)
    _, steps, _ = episode_return(env, lambda obs, k: np.zeros(2))
    assert steps == 400
    env.close()
