"""The drag kernel against MuJoCo's own fluid models, and those models as fluid conditions.

The references are MuJoCo's compiled passive forces (`mj_forward` of a one-box model with a
medium, read back from qfrc_passive), never this repository's code, and the mechanics by hand:

- translation: per face, the pressure law with C_D = 1 is -1/2 rho A (v.n)^2 n on the faces
  moving into the fluid, summed -1/2 rho A_i |v_i| v_i per body axis: MuJoCo's inertia-box
  force, to rounding, for any direction and orientation;
- rotation about a body axis x of a box a x b x c: a point of the face y = b/2 moves into the
  fluid at |w z| on the half z w < 0, so that face pair gives -rho a w|w| int_0^{c/2} 2 z^3 dz
  = -rho a c^4 w|w| / 64 and the z faces -rho a b^4 w|w| / 64: MuJoCo's formula. The patch law
  evaluates u.n at k patch centres per edge, the midpoint rule of that cubic, whose ratio to the
  integral is 1 - 2/k^2 for even k (half the torque at the default k = 2) and
  16 m^2 (m + 1)^2 / k^4 for odd k = 2m + 1 (none at k = 1).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fluid_sim_node import SimConfig, open_world
from fluid_sim_node.config import ConfigError
from fluid_sim_node.fluid import drag_wrench_pressure, quat_to_matrix

SIZE = (0.1, 0.1, 0.01)  # one box of the reference fish, m
RHO = 998.2


def mujoco_box_wrench(rho: float, quat_xyzw, v_world, w_body) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's inertia-box fluid force (world frame) and torque (body frame) on one free
    uniform box of SIZE, from its passive forces."""
    import mujoco

    sx, sy, sz = SIZE
    m = RHO * sx * sy * sz
    inertia = [float(i) for i in m / 12 * np.array([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])]
    model = mujoco.MjModel.from_xml_string(
        f'<mujoco><option density="{rho!r}" viscosity="0" gravity="0 0 0"/><worldbody>'
        f'<body><freejoint/><inertial pos="0 0 0" mass="{m!r}" '
        f'diaginertia="{inertia[0]!r} {inertia[1]!r} {inertia[2]!r}"/></body>'
        "</worldbody></mujoco>"
    )
    data = mujoco.MjData(model)
    x, y, z, w = quat_xyzw
    data.qpos[3:7] = [w, x, y, z]  # MuJoCo's order
    data.qvel[:3] = v_world
    data.qvel[3:6] = w_body  # a free joint's angular velocity is in body axes
    mujoco.mj_forward(model, data)
    return data.qfrc_passive[:3].copy(), data.qfrc_passive[3:6].copy()


def random_rotations(n: int, seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_the_pressure_law_is_mujocos_inertia_box_model_for_translation(k):
    """Any direction, any orientation, any patch count: the same force to rounding, and no
    torque about the centre of mass in either."""
    rng = np.random.default_rng(7)
    for quat in random_rotations(20, k):
        v = rng.normal(size=3) * rng.uniform(0.01, 3.0)
        F_mj, T_mj = mujoco_box_wrench(RHO, quat, v, np.zeros(3))
        R = quat_to_matrix(quat)[None]
        F, T = drag_wrench_pressure(v[None], np.zeros((1, 3)), R, SIZE, k, RHO, 1.0)
        scale = 0.5 * RHO * 0.01 * (v @ v)  # the broadside force at this speed, N
        np.testing.assert_allclose(F[0], F_mj, rtol=0, atol=1e-12 * scale)
        assert np.abs(T).max() < 1e-12 * scale * 0.1 and np.abs(T_mj).max() < 1e-12 * scale


def midpoint_ratio(k: int) -> float:
    """The patch law's rotational torque over the exact integral (module docstring)."""
    if k % 2 == 0:
        return 1 - 2 / k**2
    m = (k - 1) // 2
    return 16 * m**2 * (m + 1) ** 2 / k**4


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_patch_laws_rotational_torque_converges_to_mujocos_formula(axis):
    """Spinning about one body axis: MuJoCo's torque is the integral of the pressure law; the
    patch law gives that times the midpoint rule's ratio, 0.5 at k = 2 (the default), 0.875 at
    4, 0.96875 at 8, and converges as 1 - 2/k^2."""
    w = np.zeros(3)
    w[axis] = 4.0
    _, T_mj = mujoco_box_wrench(RHO, (0.0, 0.0, 0.0, 1.0), np.zeros(3), w)
    a = SIZE[axis]
    b, c = (SIZE[i] for i in range(3) if i != axis)
    by_hand = -RHO * a * (b**4 + c**4) * 16.0 / 64  # w|w| = 16
    assert T_mj[axis] == pytest.approx(by_hand, rel=1e-12)
    for k in range(1, 9):
        _, T = drag_wrench_pressure(np.zeros((1, 3)), w[None], np.eye(3)[None], SIZE, k, RHO, 1.0)
        assert T[0, axis] == pytest.approx(midpoint_ratio(k) * by_hand, rel=1e-12, abs=1e-18)
        others = [i for i in range(3) if i != axis]
        assert np.abs(T[0, others]).max() < 1e-15


def test_mujocos_fluid_models_need_the_mujoco_engine_and_no_skin_friction():
    for model in ("mujoco-box", "mujoco-ellipsoid"):
        with pytest.raises(ConfigError) as err:
            SimConfig(drag_model=model, engine="pybullet")
        assert str(err.value) == (
            f"drag_model {model} is MuJoCo's own fluid model: it needs engine mujoco, not pybullet"
        )
        with pytest.raises(ConfigError, match="skin_friction is a term of the pressure model"):
            SimConfig(drag_model=model, engine="mujoco", skin_friction=0.01)
        assert not SimConfig(drag_model=model, engine="mujoco").compiled


@pytest.mark.parametrize("model", ["mujoco-box", "mujoco-ellipsoid"])
@pytest.mark.parametrize("v0, axis", [(0.2, 2), (1.0, 2)])
def test_a_fish_coasting_broadside_under_mujocos_models_decays_as_eq_2(model, v0, axis):
    """A straight neutral fish moving across its plane: both models give each box eq. 2's
    broadside drag with the paper's C_D (the box model's medium C_D rho; the ellipsoid's blunt
    coefficient 2 C_D / pi on its projected area pi/4 of the face), nothing else acts (an
    ellipsoid's added-mass terms vanish along a principal axis without rotation), so the fish
    follows v0 / (1 + k v0 t / m) by hand. MuJoCo integrates the force explicitly, first order
    in its step: at 1 m/s the default 1/240 s takes (k/m) v dt = 0.31 of the speed away in one
    step, so the check runs at 1/3840 s (64 substeps), where the explicit scheme is within 1 %
    (swimming speeds are far lower: docs/model.md, "MuJoCo's fluid models")."""
    c = SimConfig(engine="mujoco", drag_model=model, fluid_density=RHO, substeps=64)
    lb = c.body_length / 3
    k_over_m = (
        0.5
        * c.drag_coefficient
        * RHO
        * (lb * c.body_width)
        / (RHO * lb * c.body_width * c.body_thickness)
    )
    vel = np.zeros(3)
    vel[axis] = v0
    with open_world(c) as w:
        w.set_velocity(vel)
        v = []
        for _ in range(120):
            w.step(np.zeros((1, 2)))
            v.append(w.com_velocity()[0])
    v = np.array(v)
    t = c.time_step * np.arange(1, 121)
    np.testing.assert_allclose(v[:, axis], v0 / (1 + k_over_m * v0 * t), rtol=0.01)
    assert np.abs(v[:, [i for i in range(3) if i != axis]]).max() < 1e-9


@pytest.mark.parametrize("model", ["mujoco-box", "mujoco-ellipsoid"])
def test_buoyancy_is_kept_under_mujocos_models(model):
    """A plate 20 % denser than water sinks flat to the terminal velocity of eq. 1 against
    eq. 2, sqrt(2 (rho_b - rho) V g / (rho C_D S)), by hand: the paper's buoyancy, MuJoCo's
    drag, the centre of mass on Newton's law with the engine's fluid force in it."""
    c = SimConfig(engine="mujoco", drag_model=model, fluid_density=RHO, body_density=1.2 * RHO)
    V = c.body_length * c.body_width * c.body_thickness
    S = c.body_length * c.body_width
    vt = math.sqrt(2 * 0.2 * RHO * V * c.gravity / (RHO * c.drag_coefficient * S))
    with open_world(c) as w:
        for _ in range(300):
            w.step(np.zeros((1, 2)))
        vz = w.com_velocity()[0, 2]
    assert vz == pytest.approx(-vt, rel=0.01)


def test_without_the_fluid_mujocos_models_apply_no_force():
    """step(fluid=False), the bare engine: MuJoCo's passive fluid forces are left out too."""
    with open_world(SimConfig(engine="mujoco", drag_model="mujoco-box", gravity=0.0)) as w:
        w.set_velocity((0.0, 0.0, 1.0))
        for _ in range(10):
            w.step(np.zeros((1, 2)), fluid=False)
        assert w.com_velocity()[0, 2] == pytest.approx(1.0, abs=1e-12)
