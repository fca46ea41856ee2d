"""The fish swims: propulsion from symmetry and physics, and the same distances in a second engine.

Open-loop gaits (controller_node.gait) drive the default fish (3 boxes of 0.1 x 0.1 x 0.01 m,
neutrally buoyant, C_D = 1.5). Where the torque limit would decide the result, it is raised to
1 N m so that the joints follow their targets and the test is about the fluid, not the motors.
Every test runs on both engines (`engine` = pybullet, mujoco).
"""

from __future__ import annotations

import numpy as np
import pytest

from controller_node import parse_gait
from evolution_node.evaluator import run_episode
from fluid_sim_node import SimConfig, open_world
from tests.engines import sim

STEPS = 300  # 5 s at 1/60 s
pytestmark = pytest.mark.usefixtures("each_engine")


def distance(spec: str, steps: int = STEPS, **kw) -> float:
    """Forward displacement (m) of the whole fish's centre of mass after `steps` under gait
    `spec`."""
    cfg = sim(**kw)
    with open_world(cfg) as w:
        return float(
            run_episode(w, parse_gait(spec, cfg.joints, cfg.time_step), steps).distance[0]
        )


def com_excursion(spec: str, steps: int = STEPS, **kw) -> float:
    """Largest distance (m) of the centre of mass from its start during the episode."""
    cfg = sim(**kw)
    gait = parse_gait(spec, cfg.joints, cfg.time_step)
    with open_world(cfg) as w:
        c0, worst = w.com_position()[0].copy(), 0.0
        for _ in range(steps):
            w.step(gait.targets())
            worst = max(worst, float(np.linalg.norm(w.com_position()[0] - c0)))
    return worst


@pytest.mark.parametrize("joints, freq", [(2, 1.0), (2, 2.0), (3, 1.5)])
def test_head_to_tail_wave_swims_head_first_and_its_mirror_as_far_back(joints, freq):
    forward = distance(f"sine:{freq}:90", joints=joints, max_torque=1.0)
    backward = distance(f"sine:{freq}:-90", joints=joints, max_torque=1.0)
    assert forward > 0.05  # > 5 cm in 5 s: it swims (the paper law: -3 mm)
    assert backward < 0
    assert abs(abs(backward) - forward) <= 0.10 * forward


def test_standing_wave_goes_nowhere():
    wave = distance("sine:1:90", max_torque=1.0)
    standing = distance("sine:1:0", max_torque=1.0)
    assert abs(standing) <= 0.05 * wave


def test_paper_law_cannot_propel_a_free_fish():
    # The literal eq. 2 (drag along -v at each centre of mass): the same wave that swims 14 cm
    # under the pressure law moves the fish by millimetres, in either direction.
    wave = distance("sine:1:90", max_torque=1.0)
    paper = distance("sine:1:90", max_torque=1.0, drag_model="paper")
    assert abs(paper) < 0.05 * wave


@pytest.mark.parametrize("substeps", [1, 4])
@pytest.mark.parametrize("spec", ["sine:2:90", "sine:6:90"])
def test_fish_in_vacuum_keeps_its_centre_of_mass(spec, substeps):
    # A water-dense body in a fluid of 1e-6 kg/m^3, no gravity: no external force, so momentum
    # conservation pins the centre of mass. Joint-coordinate integration alone moves it by
    # ~36 mm at 2 Hz in 5 s (1/60 s); the bound is 2 % of what the same gait swims in water.
    bound = 0.02 * abs(distance(spec, substeps=substeps))
    drift = com_excursion(
        spec,
        substeps=substeps,
        fluid_density=1e-6,
        body_density=998.2,
        gravity=0.0,
        max_torque=1.0,
    )
    assert drift <= bound
    raw = com_excursion(
        spec,
        substeps=substeps,
        fluid_density=1e-6,
        body_density=998.2,
        gravity=0.0,
        max_torque=1.0,
        com_correction=False,
    )
    assert raw > drift  # the artefact is there without the correction (it can fail)


def test_slow_bend_fast_unbend_swims_forward_paper_eq_9():
    # Paper eq. 7-9 with the torque not binding: a tail stroke that unbends 3x faster than it
    # bends moves forward, the symmetric stroke less, the reverse stroke backward
    # (MuJoCo with the pressure law: +35, +6, -22 mm).
    fast_unbend = distance("stroke:1:3", max_torque=1.0)
    symmetric = distance("stroke:1:1", max_torque=1.0)
    fast_bend = distance("stroke:1:0.333", max_torque=1.0)
    assert fast_unbend > symmetric > fast_bend
    assert fast_unbend > 0.01 and fast_bend < -0.005


def test_torque_limit_binds_in_water_so_fast_gaits_swim_farther_in_air():
    # The paper's density effect at the defaults (0.01 N m): at 4 Hz the water's load caps the
    # joints, while air lets them follow; at 1 Hz the torque suffices in both fluids.
    water, air = distance("sine:4:90"), distance("sine:4:90", fluid_density=1.2)
    assert air > 2 * water
    slow_water, slow_air = distance("sine:1:90"), distance("sine:1:90", fluid_density=1.2)
    assert slow_air == pytest.approx(slow_water, rel=0.05)


# ------------------------------------------------------------------ the second engine
# MuJoCo (fluid_sim_node.referee) builds the same fish, applies the same pressure law per
# patch explicitly at 1/1200 s, and runs the same servo law through its own velocity actuators.
# Tolerance: 3 % of the distance plus 2 mm. What differs is not the physics but the machinery:
# PyBullet's velocity motor is a constraint that reaches the commanded speed within one engine
# step, MuJoCo's actuator (kv = 0.1 N m s/rad) has a time constant of ~3 ms, which lags the
# joint by ~1-2 deg at 2 Hz; and both integrators are first order (PyBullet 1/240 s, MuJoCo
# 1/1200 s): halving PyBullet's step (8 substeps) moves the waves' distances by 0.2-1.2 %.
# Measured: 0.4-1.4 % for the waves, 1.0-1.1 mm for the strokes.
CASES = [
    ("sine:1:90", 2),
    ("sine:1:-90", 2),
    ("sine:2:90", 2),
    ("sine:1.5:60", 3),
    ("sine:1:45", 5),
    ("stroke:1:3", 2),
    ("stroke:1:0.333", 2),
]


@pytest.mark.parametrize("spec, joints", CASES)
def test_distances_agree_with_mujoco(spec, joints):
    from fluid_sim_node.referee import MujocoFish  # MuJoCo is in the test extra

    cfg = SimConfig(joints=joints, max_torque=1.0)
    gait = parse_gait(spec, joints, cfg.time_step)
    targets = np.array([gait.targets()[0] for _ in range(STEPS)])
    com = MujocoFish(cfg, dt=1 / 1200, kv=0.1).run(targets)
    reference = com[-1, 0] - com[0, 0]
    ours = distance(spec, joints=joints, max_torque=1.0)
    assert abs(ours - reference) <= 0.03 * abs(reference) + 0.002, (ours, reference)
