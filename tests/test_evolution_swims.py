"""Evolution finds real swimming: a rhythmic, travelling fish that nears the best sine gait.

In water, under the default fish and limits. The run evolves on the MuJoCo world (the
experiments' engine, 20x faster here than PyBullet); every fish it finds is then measured on
PyBullet (the nodes' engine, what `make demo` runs), so the tests also show that an evolved
controller swims the same on both engines.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller_node import Network
from evolution_node.config import EvolutionConfig
from evolution_node.evaluator import run_episode
from evolution_node.inprocess import evolve
from fluid_sim_node import SimConfig, open_world
from fluidfish_lab.analysis.gaits import SWEEP, best_sine_gaits
from fluidfish_lab.analysis.rhythm import joint_rhythm


@pytest.fixture(scope="module")
def water_run():
    return evolve(EvolutionConfig(generations=30, population=30, seed=1, engine="mujoco"))


def rhythm_of(genome, joints=2):
    sim = SimConfig(joints=joints)
    with open_world(sim) as w:
        out = run_episode(w, Network(joints, genome[None]), 300, record=True)
    theta = out.trajectory.theta[:, 0]
    freq, amp = joint_rhythm(theta, sim.time_step)
    # Share of the tail's spectral energy above 10 Hz (the 30 Hz chatter of the old physics).
    x = theta[150:, -1] - theta[150:, -1].mean()
    spec = np.abs(np.fft.rfft(x)) ** 2
    hz = np.fft.rfftfreq(x.size, sim.time_step)
    return float(out.distance[0]), freq, amp, float(spec[hz > 10].sum() / spec.sum())


@pytest.mark.parametrize("generation", [4, 29])  # demo-sized (5 generations) and 30
def test_evolved_fish_oscillates_and_travels(water_run, generation):
    best = max(water_run.generations[: generation + 1], key=lambda r: r.best_fitness)
    distance, freq, amp, chatter = rhythm_of(np.array(best.best_genome))
    assert distance > 0.1  # 10 cm in 5 s (the old physics: 3.5 mm)
    assert 0.3 <= freq[-1] <= 6.0
    assert amp[-1] >= 10.0
    assert chatter < 0.05


def test_thirty_generations_reach_70_percent_of_the_best_sine_gait(water_run):
    best_gait = float(best_sine_gaits(SimConfig()).max())
    evolved = rhythm_of(water_run.best_genome)[0]
    assert evolved >= 0.7 * best_gait, (evolved, best_gait, SWEEP)


def test_best_fitness_never_decreases(water_run):
    so_far = [r.best_fitness_so_far for r in water_run.generations]
    assert all(b >= a for a, b in zip(so_far, so_far[1:]))
