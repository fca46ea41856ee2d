"""The fluid core against physics worked out by hand (never against the code's own output).

Every test runs on both engines (`engine` = pybullet, mujoco): the same physics, checked by hand
twice. Reference fish: 3 boxes of 0.1 x 0.1 x 0.01 m (0.3 m long), C_D = 1.5, g = 9.807, dt = 1/60
s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fluid_sim_node import PAPER_DENSITIES, BatchWorld, SimConfig, open_world
from fluid_sim_node.fluid import (
    DragIntegrator,
    drag_force_paper,
    drag_wrench_pressure,
    projected_area,
    quat_to_matrix,
)
from tests.engines import sim

DT = 1.0 / 60.0
G = 9.807
CD = 1.5
L, W, T = 0.30, 0.10, 0.01
MODELS = ("paper", "pressure")


pytestmark = pytest.mark.usefixtures("each_engine")


def world(**kw) -> BatchWorld:
    return open_world(sim(**kw))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("rho", PAPER_DENSITIES)
def test_neutral_fish_at_rest_stays_at_rest(rho, model):
    with world(fluid_density=rho, drag_model=model) as w:
        start = w.body_positions()
        for _ in range(300):
            w.step(np.zeros((1, 2)))
        drift = np.abs(w.body_positions() - start).max()
    assert drift < 1e-9


def test_drag_force_by_hand():
    # 1 m/s along the body axis in water: F = 1/2 * 1.5 * 998.2 * (0.1 * 0.01) * 1^2 = 0.74865 N.
    R = np.eye(3)[None]
    F = drag_force_paper(np.array([[1.0, 0, 0]]), R, (0.1, 0.1, 0.01), 998.2, 1.5)
    assert F[0] == pytest.approx([-0.74865, 0, 0], rel=1e-12)
    # 2 m/s flat-on (z): 1/2 * 1.5 * 998.2 * 0.01 * 4 = 29.946 N.
    F = drag_force_paper(np.array([[0, 0, -2.0]]), R, (0.1, 0.1, 0.01), 998.2, 1.5)
    assert F[0] == pytest.approx([0, 0, 29.946], rel=1e-12)
    # Projected area at 45 deg between x and z: (0.001 + 0.01) / sqrt(2).
    u = np.array([1.0, 0.0, 1.0]) / math.sqrt(2)
    assert projected_area((0.1, 0.1, 0.01), u) == pytest.approx(0.011 / math.sqrt(2), rel=1e-12)


def test_pressure_equals_eq2_along_a_face_normal():
    # Translation along a face normal, any box orientation: pressure = eq. 2 = 1/2 C_D rho A v^2.
    rng = np.random.default_rng(3)
    q = rng.normal(size=(60, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = quat_to_matrix(q)
    size = (0.1, 0.1, 0.01)
    axis = np.arange(60) % 3
    speed = rng.uniform(0.01, 10, size=60) * np.where(np.arange(60) % 2, 1, -1)
    v = R[np.arange(60), :, axis] * speed[:, None]  # along body axis `axis`, world frame
    Fp = drag_force_paper(v, R, size, 998.2, CD)
    for k in (1, 2, 3):
        Ff, Tf = drag_wrench_pressure(v, np.zeros_like(v), R, size, k, 998.2, CD)
        np.testing.assert_allclose(Ff, Fp, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(Tf, 0.0, atol=1e-14)


def test_pressure_force_by_hand_oblique_and_sliding():
    # Body axes = world. v = (1, 0, -2) m/s in water on a 0.1 x 0.1 x 0.01 box: each leading face
    # pushes along its own normal, F = -1/2 C_D rho (A_x vx|vx|, 0, A_z vz|vz|)
    # = -748.65 * (0.001 * 1, 0, 0.01 * -4) = (-0.74865, 0, 29.946) N; eq. 2 would instead give
    # -1/2 C_D rho S |v| v with S = (0.001 + 2 * 0.01) / sqrt(5), |v| = sqrt(5): along -v,
    # -748.65 * 0.021 * (1, 0, -2) = (-15.72, 0, 31.44) N.
    R = np.eye(3)[None]
    F, T = drag_wrench_pressure(
        np.array([[1.0, 0, -2.0]]), np.zeros((1, 3)), R, (0.1, 0.1, 0.01), 2, 998.2, CD
    )
    assert F[0] == pytest.approx([-0.74865, 0, 29.946], rel=1e-12)
    assert np.abs(T).max() < 1e-14
    Fp = drag_force_paper(np.array([[1.0, 0, -2.0]]), R, (0.1, 0.1, 0.01), 998.2, CD)
    assert Fp[0] == pytest.approx([-748.65 * 0.021, 0, 748.65 * 0.021 * 2], rel=1e-12)
    # A plate sliding along its own surface (x) at 1 m/s feels only its 1 cm edge:
    # 748.65 * 0.001 = 0.74865 N. Skin friction C_f = 0.01 adds 1/2 C_f rho a |u_t| u_t on every
    # face the flow slides along: both 0.01 m^2 plate faces and both 0.001 m^2 side faces (the
    # x faces move along their normal): 1/2 * 0.01 * 998.2 * 0.022 * 1^2.
    F, _ = drag_wrench_pressure(
        np.array([[1.0, 0, 0]]), np.zeros((1, 3)), R, (0.1, 0.1, 0.01), 2, 998.2, CD, cf=0.01
    )
    assert F[0] == pytest.approx([-0.74865 - 0.5 * 0.01 * 998.2 * 0.022, 0, 0], rel=1e-12)


def test_pressure_model_damps_rotation_by_hand():
    # A plate of 0.1 x 0.1 x 0.01 m spinning at w_y = 3 rad/s: a point r moves with
    # u = w x r = (3 z, 0, -3 x). With k = 1 every patch sits at its face's centre, where u has no
    # normal part: no torque. With k = 2, the z faces (patches 0.05 x 0.05 = 0.0025 m^2 at
    # x = +-0.025) each lead with 2 patches at |un| = 3 * 0.025 = 0.075 m/s, torque arm 0.025 m;
    # the
    # x faces (patches 0.05 x 0.005 = 0.00025 m^2 at z = +-0.0025) each lead with 2 patches at
    # |un| = 0.0075 m/s, arm 0.0025 m. Every term opposes the spin (1/2 C_D rho = 748.65).
    w = np.array([[0.0, 3.0, 0.0]])
    _, T1 = drag_wrench_pressure(
        np.zeros((1, 3)), w, np.eye(3)[None], (0.1, 0.1, 0.01), 1, 998.2, CD
    )
    assert np.abs(T1).max() < 1e-15
    _, T2 = drag_wrench_pressure(
        np.zeros((1, 3)), w, np.eye(3)[None], (0.1, 0.1, 0.01), 2, 998.2, CD
    )
    expect = -(4 * 748.65 * 0.0025 * 0.075**2 * 0.025 + 4 * 748.65 * 0.00025 * 0.0075**2 * 0.0025)
    assert T2[0, 1] == pytest.approx(expect, rel=1e-12)
    assert abs(T2[0, 0]) < 1e-15 and abs(T2[0, 2]) < 1e-15


def terminal_velocity(rho_b, rho_f):
    V = L * W * T
    S = L * W  # falling flat: the plate's face
    return math.sqrt(2 * abs(rho_b - rho_f) * V * G / (rho_f * CD * S))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize(
    "rho_f, ratio, approach_tol",
    [
        (998.2, 1.2, 0.01),
        (998.2, 0.8, 0.01),
        (1.2, 1.5, 0.01),
        (600.0, 1.1, 0.01),
        # Half the fluid's density rises with a = g and reaches v_t within tau = v_t/a = 1.6 steps:
        # no one-step scheme follows a transient shorter than its step; the terminal velocity is
        # still exact, the first step overshoots the curve by 7.5 % of v_t.
        (400.0, 0.5, 0.08),
    ],
)
def test_sinking_and_rising_follow_the_analytic_curve(model, rho_f, ratio, approach_tol):
    rho_b = ratio * rho_f
    vt = terminal_velocity(rho_b, rho_f)
    a = G * abs(rho_b - rho_f) / rho_b  # net acceleration at rest, m/s^2
    sign = -1.0 if rho_b > rho_f else 1.0
    with world(fluid_density=rho_f, body_density=rho_b, drag_model=model) as w:
        vz = []
        for _ in range(300):
            w.step(np.zeros((1, 2)))
            vz.append(w.com_velocity()[0, 2])
    vz = sign * np.array(vz)
    t = DT * np.arange(1, 301)
    analytic = vt * np.tanh(t * a / vt)  # m dv/dt = (rho_b - rho_f) V g - k v^2, from rest
    assert vz[-1] == pytest.approx(vt, rel=0.01)
    # The approach (time constant v_t/a, >= 5 steps for the 1 % cases) within tol of v_t at every
    # step; the one-step scheme is first order in that transient, so relative to v(t) the first
    # steps are off by up to ~2 %, and within 1 % after 6 time constants.
    assert np.abs(vz - analytic).max() < approach_tol * vt
    settled = t > 6 * vt / a
    np.testing.assert_array_less(np.abs(vz - analytic)[settled], 0.01 * analytic[settled])


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("v0, axis", [(0.5, 2), (5.0, 2), (2.0, 0), (10.0, 0), (0.5, 1)])
def test_coasting_decays_as_the_exact_solution(model, v0, axis):
    # Neutral body, so only drag acts: m dv/dt = -k v^2, v(t) = v0 / (1 + k v0 t / m), per box.
    rho = 998.2
    lb = L / 3
    area = [W * T, lb * T, lb * W][axis]
    k_over_m = 0.5 * CD * rho * area / (rho * lb * W * T)
    _assert_coasts_as_the_exact_solution(v0, axis, k_over_m, fluid_density=rho, drag_model=model)


def _assert_coasts_as_the_exact_solution(v0: float, axis: int, k_over_m: float, **kw) -> None:
    """A fish set moving at v0 along `axis`, motors at rest, 300 control steps: its velocity
    is v0 / (1 + k v0 t / m) within 1 %."""
    vel = np.zeros(3)
    vel[axis] = v0
    with world(**kw) as w:
        w.set_velocity(vel)
        v = []
        for _ in range(300):
            w.step(np.zeros((1, 2)))
            v.append(w.com_velocity()[0, axis])
    t = DT * np.arange(1, 301)
    exact = v0 / (1 + k_over_m * v0 * t)
    np.testing.assert_allclose(v, exact, rtol=0.01)


@pytest.mark.parametrize("axis", [0, 1])
def test_coasting_with_skin_friction_decays_as_the_exact_solution(axis):
    # The same law with the tangential term: a box sliding along x (or y) at v feels pressure
    # on its leading face, 1/2 C_D rho W T v^2 (x) or 1/2 C_D rho lb T v^2 (y), and skin friction
    # 1/2 C_f rho a v^2 on the four faces the flow slides along: along x both plate faces
    # (lb W) and both y faces (lb T), along y both plate faces and both x faces (W T). So still
    # m dv/dt = -k v^2 with k = 1/2 rho (C_D A_lead + C_f A_slide); C_f = 0.05 makes the skin
    # term 73 % of the pressure term either way, so leaving it out fails by far.
    rho, cf, v0 = 998.2, 0.05, 2.0
    lb = L / 3
    lead = [W * T, lb * T][axis]
    slide = [2 * (lb * W + lb * T), 2 * (lb * W + W * T)][axis]
    k_over_m = 0.5 * rho * (CD * lead + cf * slide) / (rho * lb * W * T)
    _assert_coasts_as_the_exact_solution(v0, axis, k_over_m, fluid_density=rho, skin_friction=cf)


@pytest.mark.parametrize("model", MODELS)
def test_drag_never_reverses_or_grows_a_velocity(model):
    # Gravity off: any change of a lone box's velocity in a step is drag's alone.
    rng = np.random.default_rng(0)
    speeds = np.geomspace(0.01, 10.0, 25)
    dirs = rng.normal(size=(25, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    q = rng.normal(size=(25, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = quat_to_matrix(q)
    v = speeds[:, None] * dirs
    w = rng.normal(size=(25, 3)) * 5
    integ = DragIntegrator(
        (0.1, 0.1, 0.01), 0.0998, [8.4e-5, 8.4e-5, 1.66e-4], 998.2, CD, DT, model
    )
    F, Tq = integ.forces(R, v, w, np.zeros((25, 3)))
    v_new = v + F / 0.0998 * DT
    assert np.all(np.einsum("bi,bi->b", v_new, v) >= 0), "drag reversed a velocity"
    if model == "paper":  # force strictly along -v: the speed must shrink
        assert np.all(np.linalg.norm(v_new, axis=1) < np.linalg.norm(v, axis=1))
    # And in the engine: a whole fish coasting from 0.01 to 10 m/s, passive joints.
    for speed in speeds[::4]:
        with world(gravity=0.0, drag_model=model) as wd:
            wd.set_velocity(speed * dirs[0])
            prev = wd.body_velocities()
            for _ in range(60):
                wd.step(passive=True)
                cur = wd.body_velocities()
                assert np.all(np.einsum("nbi,nbi->nb", cur, prev) >= 0), f"reversed at {speed} m/s"
                assert np.linalg.norm(cur) <= np.linalg.norm(prev) * (1 + 1e-12), (
                    f"grew at {speed} m/s"
                )
                prev = cur


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("rho", [1.2, 998.2])
def test_kinetic_energy_never_increases_without_gravity(model, rho):
    rng = np.random.default_rng(7)
    with world(gravity=0.0, fluid_density=rho, drag_model=model, joints=3) as w:
        w.set_velocity(rng.normal(size=3), rng.normal(size=3) * 3, rng.normal(size=3) * 4)
        energy = [w.kinetic_energy()[0]]
        for _ in range(300):
            w.step(passive=True)
            energy.append(w.kinetic_energy()[0])
    energy = np.array(energy)
    assert energy[-1] < 0.5 * energy[0]
    assert np.all(np.diff(energy) <= 1e-12 * energy[0]), "kinetic energy rose"


def open_loop(n_fish, n_joints, steps, seed):
    """Distinct sinusoidal targets per fish: (steps, n_fish, n_joints), rad."""
    rng = np.random.default_rng(seed)
    freq = rng.uniform(0.5, 4, size=(n_fish, 1))
    phase = rng.uniform(0, 2 * np.pi, size=(n_fish, n_joints))
    t = DT * np.arange(steps)[:, None, None]
    return 0.5 * np.sin(2 * np.pi * freq[None] * t + phase[None])


@pytest.mark.parametrize("model", MODELS)
def test_fish_in_a_batch_moves_exactly_as_alone(model):
    targets = open_loop(30, 2, 300, seed=5)
    with world(batch_size=30, drag_model=model) as wb:
        batch = []
        for s in range(300):
            wb.step(targets[s])
            batch.append(wb.body_positions())
    batch = np.array(batch)
    for k in (0, 17, 29):
        with world(batch_size=1, drag_model=model) as w1:
            alone = []
            for s in range(300):
                w1.step(targets[s, k : k + 1])
                alone.append(w1.body_positions())
        assert np.array_equal(np.array(alone)[:, 0], batch[:, k])
    assert np.abs(batch[-1, :, :, 0] - batch[-1, 0, :, 0]).max() > 1e-4  # the fish did differ


def test_two_runs_are_bit_identical():
    targets = open_loop(4, 3, 200, seed=9)
    runs = []
    for _ in range(2):
        with world(batch_size=4, joints=3, drag_model="pressure") as w:
            start = w.body_positions()
            for s in range(200):
                w.step(targets[s])
            runs.append((w.body_positions(), w.body_velocities(), w.joint_angles()))
    for a, b in zip(*runs):
        assert np.array_equal(a, b)
    # ... and there was something to repeat: every fish moved and bent (bodies a centimetre or
    # more from their start, joints off straight).
    assert np.all(np.abs(runs[0][0] - start).max(axis=(1, 2)) > 0.01)
    assert np.all(np.abs(runs[0][2]).max(axis=1) > 0.05)


@pytest.mark.parametrize("joints", [2, 3, 5])
def test_same_motion_in_every_fluid_when_torque_scales_with_density(joints):
    # Body density = fluid density: mass, drag, buoyancy and weight all scale with rho, so with
    # the torque limit scaled too the equations of motion are the same in every fluid.
    targets = open_loop(1, joints, 120, seed=joints)
    paths = []
    for rho in PAPER_DENSITIES:
        with world(
            fluid_density=rho, joints=joints, scale_torque_with_density=True, max_torque=0.05
        ) as w:
            path = []
            for s in range(120):
                w.step(targets[s])
                path.append(w.body_positions())
            paths.append(np.array(path))
    for path in paths[1:]:
        np.testing.assert_allclose(path, paths[0], rtol=0, atol=1e-9)
    assert np.abs(paths[0] - paths[0][0]).max() > 1e-3


def test_fixed_torque_limit_binds_in_water_not_in_air():
    # The documented default: the same command makes the joints reach a larger speed in air.
    targets = open_loop(1, 2, 120, seed=1) * 0 + np.radians(30)
    peak = {}
    for rho in (1.2, 998.2):
        with world(fluid_density=rho) as w:
            speeds = []
            for s in range(30):
                w.step(targets[s] * (-1) ** (s // 10))
                speeds.append(np.abs(w.joint_velocities()).max())
            peak[rho] = max(speeds)
    assert peak[1.2] > 1.3 * peak[998.2]


@pytest.mark.parametrize("joints", [2, 3, 5])
def test_fish_geometry_keeps_total_length_and_neutral_mass(joints):
    with world(joints=joints) as w:
        pos = w.body_positions()[0]
        box = L / (joints + 1)
        np.testing.assert_allclose(np.diff(pos[:, 0]), -box, rtol=1e-12)
        assert pos[0, 0] - pos[-1, 0] + box == pytest.approx(L)
        assert w.box_mass * (joints + 1) == pytest.approx(998.2 * L * W * T)
        assert np.abs(w.com_position()).max() < 1e-15


@pytest.mark.parametrize("joints", [2, 5])
def test_world_state_matches_the_engine(joints, each_engine):
    """The PyBullet world derives the boxes' states by kinematics, the MuJoCo world converts its
    engine's spatial velocities to centre-of-mass ones: each engine's own per-body answer
    (PyBullet's link states, MuJoCo's mj_objectVelocity) must agree."""
    targets = open_loop(3, joints, 90, seed=joints)
    with world(batch_size=3, joints=joints, drag_model="pressure") as w:
        w.set_velocity([0.1, 0.05, -0.2], [0.3, -0.2, 0.5])
        for s in range(90):
            w.step(targets[s])
        pos, quat, v, om = (
            w.body_positions(),
            w.body_orientations(),
            w.body_velocities(),
            w.body_angular_velocities(),
        )
        assert np.abs(pos[:, :, 1]).max() > 1e-3  # left the plane: a 3D check
        if each_engine == "mujoco":
            import mujoco

            m, d = w.model, w.data
            mujoco.mj_forward(m, d)
            vel = np.zeros(6)
            for k in range(3):
                for j in range(joints + 1):
                    body = 1 + k * (joints + 1) + j
                    mujoco.mj_objectVelocity(
                        m, d, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0
                    )  # (w, v) at the COM
                    np.testing.assert_allclose(pos[k, j], d.xipos[body], atol=1e-12)
                    np.testing.assert_allclose(v[k, j], vel[3:], atol=1e-9)
                    np.testing.assert_allclose(om[k, j], vel[:3], atol=1e-9)
                    assert abs(abs(np.dot(quat[k, j], np.roll(d.xquat[body], -1))) - 1) < 1e-12
            return
        from fluid_sim_node.pybullet_world import pb

        for k, body in enumerate(w._bodies):
            for j, st in enumerate(
                pb.getLinkStates(
                    body,
                    list(range(joints)),
                    computeLinkVelocity=1,
                    computeForwardKinematics=1,
                    physicsClientId=w._client,
                ),
                start=1,
            ):
                np.testing.assert_allclose(pos[k, j], st[0], atol=1e-12)
                assert abs(abs(np.dot(quat[k, j], st[1])) - 1) < 1e-12
                np.testing.assert_allclose(v[k, j], st[6], atol=1e-9)
                np.testing.assert_allclose(om[k, j], st[7], atol=1e-9)


def test_swim_task_is_eq_11_by_hand_and_ends():
    # A fish coasting at 0.2 m/s in a fluid of 1e-6 kg/m^3, no gravity: the centre of mass moves
    # exactly v0 dt per control step (semi-implicit Euler with no force), so x(t) = v0 t dt and
    # F = sum_{t=1}^{T} x(t) = v0 dt T (T + 1) / 2.
    from fluid_sim_node import SwimTask, TaskError

    v0, T = 0.2, 30
    with world(fluid_density=1e-6, body_density=998.2, gravity=0.0) as w:
        task = SwimTask(w, T)
        w.set_velocity((v0, 0.0, 0.0))
        while not task.done:
            task.step(np.zeros((1, 2)))
        assert task.fitness[0] == pytest.approx(v0 * DT * T * (T + 1) / 2, rel=1e-9)
        assert task.distance[0] == pytest.approx(v0 * DT * T, rel=1e-9)
        with pytest.raises(TaskError, match="ended after 30 steps"):
            task.step(np.zeros((1, 2)))
        task.reset()
        assert task.t == 0 and task.fitness[0] == 0 and abs(task.distance[0]) < 1e-15


def test_a_diverging_fish_is_flagged_and_the_others_go_on_unchanged():
    """Fish 1 set off head-first at 80 m/s (quadratic drag, v0 / (1 + k v0 t), brings it to
    7.3 m/s after the first control step, still past runaway_speed = 5 m/s here) and fish 2 at an
    infinite speed are flagged and held at
    the start pose; fish 0 and 3 move exactly as in a world without them
    (bodies without contacts are independent), and the task scores the flagged fish NaN."""
    from fluid_sim_node import SwimTask

    targets = open_loop(4, 2, 120, seed=3)
    kick = np.zeros((4, 3))
    kick[1, 0], kick[2, 2] = 80.0, math.inf
    with (
        world(batch_size=4, runaway_speed=5.0) as wb,
        world(batch_size=4, runaway_speed=5.0) as ref,
    ):
        task = SwimTask(wb, 120)
        wb.set_velocity(linear=kick)
        ref.reset()
        for s in range(120):
            task.step(targets[s])
            ref.step(targets[s])
        assert wb.diverged.tolist() == [False, True, True, False]
        for k in (0, 3):
            assert np.array_equal(wb.body_positions()[k], ref.body_positions()[k])
        assert np.all(np.isfinite(wb.body_positions()))  # the flagged fish are held, finite
        assert np.isnan(task.fitness[[1, 2]]).all() and np.isfinite(task.fitness[[0, 3]]).all()
        assert np.isnan(task.distance[[1, 2]]).all()
        task.reset()  # a new episode clears the flags
        assert not wb.diverged.any()


def test_a_world_too_large_to_build_is_refused_up_front():
    from evolution_node.config import EvolutionConfig
    from fluid_sim_node import ConfigError

    with pytest.raises(ConfigError, match="10000 fish x 21 boxes = 210000 bodies"):
        SimConfig(batch_size=10000, joints=20)
    SimConfig(batch_size=476, joints=20)  # 9 996 bodies: builds
    with pytest.raises(ConfigError, match="split the population over workers"):
        EvolutionConfig(population=6000, joints=2)
    EvolutionConfig(
        population=6000, joints=2, workers=("/w0", "/w1")
    )  # 3 000 fish (9 000 bodies) a worker
