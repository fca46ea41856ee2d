"""Added mass (`added_mass`, the MuJoCo world) against the mechanics worked out by hand.

A box of the reference fish is a plate a x w x t = 0.1 x 0.1 x 0.01 m (2 joints, 3 boxes), as
dense as water unless a test says otherwise. Strip theory gives each box, moving broadside
(along its normal, body z), the fluid of rho pi w^2 / 4 per unit length:
m_a = 998.2 pi 0.01 0.1 / 4 = 0.78399 kg against its own 0.09982 kg; edgewise nothing. So:

- a plate pulled broadside by a constant force F accelerates at F / (m + m_a), edgewise at F / m;
- a plate coasting under quadratic drag, m dv/dt = -k v^2, keeps v(t) = v0 / (1 + k v0 t / m)
  with m its own mass edgewise and m + m_a broadside (k = 1/2 rho C_D A for each box);
- no outside force: the body's momentum plus the fluid's impulse m_a (n.v) n is constant, and
  the kinetic energy of body and fluid (1/2 m_a (n.v)^2 and the rotational terms) is not
  created: its error is the integrator's, shrinking with the step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fluid_sim_node import SimConfig, open_world
from fluid_sim_node.config import ConfigError

RHO, G = 998.2, 9.807
A, W, T = 0.1, 0.1, 0.01  # one box, m
V = A * W * T
MA = RHO * math.pi * W * W * A / 4  # 0.78399 kg


def world(**kw):
    base = dict(engine="mujoco", batch_size=1, joints=2, drag_coefficient=1e-6, max_torque=1.0)
    base.update(kw)
    return open_world(SimConfig(**base))


@pytest.mark.parametrize("ca", [0.0, 1.0, 0.5])
def test_a_plate_pulled_broadside_accelerates_at_f_over_m_plus_the_added_mass(ca):
    """Twice as dense as water, the fish starts at rest, flat: its weight less its buoyancy,
    (2 rho - rho) V g a box, pulls it broadside. After one control step it moves at a t with
    a = rho V g / (2 rho V + C_a m_a): g / 2 without added mass, 0.99523 m/s^2 with it (the drag
    at that speed is below 1e-8 of the force here, C_D = 1e-6)."""
    w = world(added_mass=ca, body_density=2 * RHO)
    w.step(np.zeros((1, 2)))
    a = -w.com_velocity()[0, 2] / (1 / 60)
    expected = RHO * V * G / (2 * RHO * V + ca * MA)
    assert a == pytest.approx(expected, rel=1e-7)
    assert w.com_velocity()[0, :2] == pytest.approx([0.0, 0.0], abs=1e-12)


@pytest.mark.parametrize("axis, area, carried", [(0, W * T, 0.0), (2, A * W, MA)])
@pytest.mark.parametrize("ca", [0.0, 1.0])
def test_a_coasting_plate_decays_with_its_own_mass_edgewise_and_the_added_mass_broadside(
    axis, area, carried, ca
):
    """v(t) = v0 / (1 + k v0 t / m) after 0.5 s from 0.5 m/s, k = 3 x 1/2 rho C_D A (C_D 1.5):
    edgewise (x) the same with and without added mass, broadside (z) slower to decay with it:
    0.02532 m/s without, 0.16038 m/s with."""
    w = world(added_mass=ca, drag_coefficient=1.5)
    v0 = 0.5
    lin = [0.0, 0.0, 0.0]
    lin[axis] = v0
    w.set_velocity(linear=tuple(lin))
    for _ in range(30):
        w.step(np.zeros((1, 2)))
    k = 3 * 0.5 * RHO * 1.5 * area
    mass = 3 * RHO * V + 3 * ca * carried
    assert w.com_velocity()[0, axis] == pytest.approx(v0 / (1 + k * v0 * 0.5 / mass), rel=1e-9)


def _impulse_and_energy(w) -> tuple[np.ndarray, float]:
    """Body momentum plus fluid impulse (3,), and the kinetic energy of body and fluid, J, of
    fish 0, from its state: per box m v + m_a (n.v) n, and 1/2 m v^2 + 1/2 w_b . I w_b plus
    1/2 m_a (n.v)^2 + 1/2 (I_ax w_x^2 + I_ay w_y^2) with I_ax = m_a w^2 / 32 (rho pi w^4 a / 128)
    and I_ay = m_a a^2 / 12 (body axes)."""
    m, inertia = w.box_mass, w.box_inertia
    v, om = w.body_velocities()[0], w.body_angular_velocities()[0]
    quats = w.body_orientations()[0]
    a = w.config.box_size[0]
    ma = MA * a / A
    impulse, energy = np.zeros(3), 0.0
    for vb, wb, (x, y, z, s) in zip(v, om, quats):
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * s), 2 * (x * z + y * s)],
                [2 * (x * y + z * s), 1 - 2 * (x * x + z * z), 2 * (y * z - x * s)],
                [2 * (x * z - y * s), 2 * (y * z + x * s), 1 - 2 * (x * x + y * y)],
            ]
        )
        n = R[:, 2]
        w_body = R.T @ wb
        un = n @ vb
        impulse += m * vb + ma * un * n
        energy += 0.5 * m * vb @ vb + 0.5 * w_body @ (inertia * w_body)
        energy += 0.5 * ma * un * un
        energy += 0.5 * (ma * W * W / 32 * w_body[0] ** 2 + ma * a * a / 12 * w_body[1] ** 2)
    return impulse, energy


@pytest.mark.parametrize("joints", [1, 2])
def test_with_no_outside_force_the_impulse_is_kept_and_no_energy_is_made(joints):
    """A fish thrown obliquely, spinning and bending, in an ideal fluid (no drag, no motors,
    neutrally buoyant) for 2 s: body momentum plus fluid impulse stays put (the Munk couple
    turns the plate broadside, which moves no momentum; within 0.5 % at 4 substeps, 0.05 % at 16),
    and the energy of body and fluid moves
    by the integrator's error only: within 2 % at the default 4 substeps, and at 16 substeps
    less than a third of that (it shrinks with the step)."""
    drift = {}
    for substeps in (4, 16):
        w = world(joints=joints, added_mass=1.0, max_torque=0.0, substeps=substeps)
        w.set_velocity(
            linear=(0.3, 0.0, 0.3),
            angular=(0.0, 0.5, 0.0),
            joint_velocities=np.full((1, joints), 2.0),
        )
        p0, e0 = _impulse_and_energy(w)
        worst = 0.0
        for _ in range(120):
            w.step(np.zeros((1, joints)))
            p, e = _impulse_and_energy(w)
            worst = max(worst, abs(e - e0) / e0)
            # (the impulse the step predicts for its end against the state's: first order)
            assert np.abs(p - p0).max() < {4: 5e-3, 16: 5e-4}[substeps] * np.abs(p0).max()
        drift[substeps] = worst
        assert not w.diverged.any()
    assert drift[4] < 0.02 and drift[16] < drift[4] / 3, drift


def _kirchhoff_plate(t_end: float, u: float, w: float, m11: float, m33: float, J: float):
    """Kirchhoff's equations of a rigid plate in the x-z plane of an ideal fluid, body axes (u
    along the plate, w along its normal, q its pitch rate, theta its pitch): m11 du/dt =
    -m33 w q, m33 dw/dt = m11 u q, J dq/dt = (m33 - m11) u w (the Munk moment), dtheta/dt = q;
    integrated by classical Runge-Kutta at 10 us. Returns (u, w, q, theta) at t_end."""
    y = np.array([u, w, 0.0, 0.0])

    def f(y):
        u, w, q, _ = y
        return np.array([-m33 * w * q / m11, m11 * u * q / m33, (m33 - m11) * u * w / J, q])

    h = 1e-5
    for _ in range(int(round(t_end / h))):
        k1 = f(y)
        k2 = f(y + h / 2 * k1)
        k3 = f(y + h / 2 * k2)
        k4 = f(y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def test_a_rigid_plate_thrown_obliquely_follows_kirchhoffs_equations():
    """The fish held straight by its servo is one plate 0.3 x 0.1 m, thrown at (0.3, 0, 0.3)
    m/s with no spin in an ideal fluid. Its masses, by hand: along it m11 = 3 rho V = 0.29946
    kg, along its normal m33 = m11 + 3 m_a = 2.65144 kg; its pitch inertia J = the body's
    m11 (0.3^2 + 0.01^2) / 12 plus the fluid's 3 m_a a^2 / 12 + 2 m_a 0.1^2 (each box's own and
    the outer boxes' broadside motion) = 0.019888 kg m^2. The Munk moment pitches it towards
    broadside (at first 0.27 m_a / J = 10.6 rad/s^2), and the edgewise speed, which carries
    little momentum, turns with it. After 0.25 s the pitch rate, the pitch and the centre's
    velocity are Kirchhoff's within 3 % at 4 substeps, and within 1 % at 16."""
    m11 = 3 * RHO * V
    m33 = m11 + 3 * MA
    J = m11 * (0.3**2 + 0.01**2) / 12 + MA * (3 * A * A / 12 + 2 * 0.1**2)
    u, w, q, theta = _kirchhoff_plate(0.25, 0.3, 0.3, m11, m33, J)
    velocity = np.array([u * math.cos(theta) + w * math.sin(theta), 0.0])
    velocity[1] = -u * math.sin(theta) + w * math.cos(theta)
    for substeps, tol in ((4, 0.03), (16, 0.01)):
        fish = world(added_mass=1.0, max_torque=1.0, substeps=substeps)
        fish.set_velocity(linear=(0.3, 0.0, 0.3))
        for _ in range(15):
            fish.step(np.zeros((1, 2)))
        assert fish.joint_angles() == pytest.approx(np.zeros((1, 2)), abs=1e-9)  # held straight
        x, y, z, s = fish.body_orientations()[0, 1]
        assert fish.body_angular_velocities()[0, 1, 1] == pytest.approx(q, rel=tol)
        assert 2 * math.atan2(y, s) == pytest.approx(theta, rel=tol)
        assert fish.com_velocity()[0, [0, 2]] == pytest.approx(velocity, rel=tol)


def test_a_fish_in_a_batch_moves_with_added_mass_bit_for_bit_as_alone():
    """Each fish's mass matrix, Jacobians and impulses are its own: three fish with different
    gaits in one world give each one's trajectory alone, bit for bit."""
    gaits = [(0.5, 0.0), (0.3, 1.0), (0.45, 2.0)]

    def targets(t, gait):
        amp, lag = gait
        ph = 2 * np.pi * 2.0 * t / 60
        return [amp * np.sin(ph), amp * np.sin(ph - 1.0 - lag)]

    batch = world(batch_size=3, added_mass=1.0, drag_coefficient=1.5, max_torque=0.01)
    alone = [world(added_mass=1.0, drag_coefficient=1.5, max_torque=0.01) for _ in gaits]
    for t in range(60):
        batch.step(np.array([targets(t, g) for g in gaits]))
        for w, g in zip(alone, gaits):
            w.step(np.array([targets(t, g)]))
    for k, w in enumerate(alone):
        assert np.array_equal(batch.body_positions()[k], w.body_positions()[0])
        assert np.array_equal(batch.joint_angles()[k], w.joint_angles()[0])


def test_the_servo_sees_the_added_mass():
    """The torque limit binds: a joint asked to swing in water turns more slowly with the fluid
    it carries, and never faster than the servo's commanded speed (12 rad/s) either way."""
    speeds = {}
    for ca in (0.0, 1.0):
        w = world(added_mass=ca, drag_coefficient=1.5, max_torque=0.01)
        top = 0.0
        for _ in range(20):
            w.step(np.array([[0.5, 0.0]]))
            top = max(top, abs(w.joint_velocities()[0, 0]))
        speeds[ca] = top
    assert speeds[1.0] < 0.5 * speeds[0.0] and speeds[0.0] <= 12.0 + 1e-9


def test_added_mass_needs_mujoco_and_no_second_model_of_it():
    with pytest.raises(ConfigError, match="added_mass needs engine mujoco"):
        SimConfig(added_mass=1.0)
    with pytest.raises(ConfigError, match="count the fluid twice"):
        SimConfig(engine="mujoco", drag_model="mujoco-ellipsoid", added_mass=1.0)
    with pytest.raises(ConfigError, match="added_mass"):
        SimConfig(engine="mujoco", added_mass=-1.0)
    assert SimConfig(engine="mujoco", drag_model="mujoco-box", added_mass=1.0).added_mass == 1.0
    assert not SimConfig(engine="mujoco", added_mass=1.0).compiled


def test_the_kernels_jacobians_are_mujocos():
    """The compiled step's Jacobian of every box's centre of mass (translation and spin, in its
    fish's velocities) is MuJoCo's own (`mj_jacBodyCom`), for bent, turned, moving fish."""
    import mujoco

    w = world(batch_size=2, joints=3, added_mass=1.0, drag_coefficient=1.5, max_torque=0.01)
    for t in range(40):
        w.step(np.array([[0.5 * np.sin(0.3 * t), -0.4, 0.3], [0.2, 0.5 * np.cos(0.2 * t), -0.5]]))
    w.set_velocity(linear=(0.1, 0.05, 0.2), angular=(0.5, -1.0, 0.3))
    w._added_mass_step(passive=True)  # the Jacobians of this state
    m, d, nv = w.model, w.data, 6 + w.n
    for k in range(w.N):
        for b in range(w.B):
            jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacBodyCom(m, d, jp, jr, 1 + k * w.B + b)
            assert np.abs(jp[:, k * nv : (k + 1) * nv] - w._am["Jp"][k, b]).max() < 1e-12
            assert np.abs(jr[:, k * nv : (k + 1) * nv] - w._am["Jr"][k, b]).max() < 1e-12
            assert not jp[:, : k * nv].any() and not jp[:, (k + 1) * nv :].any()
