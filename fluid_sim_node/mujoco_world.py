"""The same batch of flat fish in MuJoCo (`engine` = mujoco): one model, numpy in and out.

Why a second engine: in PyBullet every fish costs Python calls each engine step (motors, two
forces per box, three state reads, two base resets), about 85 % of a generation. MuJoCo holds
the whole batch in one model whose state, controls and applied forces are arrays, so an engine
step is four C calls for all fish plus compiled loops: 7-8x faster at 30 fish (docs/model.md,
"Two engines"). Its servo is also the exact one: PyBullet's projected Gauss-Seidel leaves the
5-joint fish's coupled motors 0.4 % short (tests/test_engines.py).

What is shared with the PyBullet world (`world.BatchWorld`): the frames and conventions, the
fluid law and its implicit integration (`fluid.DragIntegrator`), the servo law, the centre of
mass on Newton's law, divergence, and every observation. What is MuJoCo's own:

- the fish: a free base box and n hinge links, each box's inertia given explicitly (a uniform
  box of the config's mass), no geoms (no contacts, nothing to collide); hinges about the
  body's y axis on the shared edge of two boxes;
- the integrator: MuJoCo's Euler (semi-implicit, like PyBullet's), gravity from the model,
  buoyancy and drag as `xfrc_applied` at each box's centre of mass, world frame (a force and a
  torque: no couples of forces, no cached link transforms);
- the servo, written out: PyBullet's velocity motor is a constraint, the joint's speed after the
  step equals the commanded speed unless that needs more than the torque limit, the joints of a
  fish solved together. Here the same box-bounded problem is solved exactly for every fish at
  once: with A = dt M^-1 on the joints (from the engine's factorised mass matrix) and v_free the
  joint speeds the step would end with without motors, tau in [-limit, limit] such that
  A tau = u - v_free on the joints not at the limit, and those at the limit pushing the way
  their speed error asks (`_servo`). MuJoCo's own velocity actuators are not used: once
  force-clamped they act explicitly, and a light fish in air overshoots its commanded speed by
  limit x dt / inertia (measured: 400 rad/s for 3 rad/s asked) and goes unstable.

An engine step: the fluid's wrenches and the servo's torques from the state, `mj_step2`
(integrate), each fish's new centre of mass from qpos/qvel by the chain's kinematics, its base
shifted by the centre-of-mass law, then `mj_step1` (kinematics and velocities) and the state
read back. The engine's derived quantities are therefore always a function of its qpos/qvel
alone: a fish's trajectory depends on nothing but its own state, and a fish in a batch moves
bit for bit as alone (also when another fish diverges and is put back at the start).

The per-body arithmetic (drag, servo, state read-out, centre-of-mass law) runs compiled
(`kernels`, numba); each kernel is the algebra of a numpy statement the tests check by hand.

MuJoCo's automatic reset on a bad state (it would reset every fish) is disabled; a fish that
diverges is caught by `BatchWorld._check_divergence` like in PyBullet.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from . import added_mass_kernels, kernels
from .config import MUJOCO_FLUID_MODELS, SimConfig
from .world import BatchWorld

__all__ = ["MujocoWorld"]

_UNSETTLED = kernels.UNSETTLED


#: MuJoCo's ellipsoid model's coefficients other than blunt drag (its defaults): slender drag,
#: angular drag, Kutta lift, Magnus lift.
ELLIPSOID_COEFFICIENTS = (0.25, 1.5, 1.0, 1.0)


def _inertial(mass: float, inertia) -> str:
    ix, iy, iz = (float(i) for i in inertia)  # repr of a float is exact in MJCF
    return f'<inertial pos="0 0 0" mass="{float(mass)!r}" diaginertia="{ix!r} {iy!r} {iz!r}"/>'


def _mjcf(c: SimConfig, sizes, masses, inertias, head_x: float) -> str:
    """The batch as MJCF: each fish a free head box and a chain of hinged boxes, of the sizes,
    masses and inertias (B, ...) of its body, head first."""
    medium, coefs = "", ""
    if c.drag_model == "mujoco-box":  # drag -1/2 rho' A |v| v per axis: rho' = C_D rho
        medium = f' density="{c.drag_coefficient * c.fluid_density!r}" viscosity="0"'
    elif c.drag_model == "mujoco-ellipsoid":
        medium = f' density="{float(c.fluid_density)!r}" viscosity="0"'
        coefs = " ".join(
            repr(float(x)) for x in (2 * c.drag_coefficient / math.pi, *ELLIPSOID_COEFFICIENTS)
        )
    inner = []
    for size, mass, inertia in zip(sizes, masses, inertias):
        part = _inertial(mass, inertia)
        if coefs:
            hx, hy, hz = (float(h) / 2 for h in size)
            part += (
                f'<geom type="box" size="{hx!r} {hy!r} {hz!r}" fluidshape="ellipsoid" '
                f'fluidcoef="{coefs}" contype="0" conaffinity="0"/>'
            )
        inner.append(part)
    links = "".join(
        f'<body pos="{-(float(sizes[j][0]) / 2 + float(sizes[j + 1][0]) / 2)!r} 0 0">'
        f'<joint type="hinge" axis="0 1 0" pos="{float(sizes[j + 1][0]) / 2!r} 0 0"/>'
        f"{inner[j + 1]}"
        for j in range(c.joints)
    )
    closing = "</body>" * c.joints
    fish = f'<body pos="{float(head_x)!r} 0 0"><freejoint/>{inner[0]}{links}{closing}</body>'
    return (
        f'<mujoco><option timestep="{float(c.engine_step)!r}" gravity="0 0 {-float(c.gravity)!r}" '
        f'integrator="Euler"{medium}><flag contact="disable" autoreset="disable"/></option>'
        f"<worldbody>{fish * c.batch_size}</worldbody></mujoco>"
    )


def _engine_warning(text: str) -> None:
    """MuJoCo's warnings (a bad state of a diverging fish) go to the log, not stdout: the world
    flags and holds that fish itself."""
    logging.getLogger("fluid_sim_node.mujoco").debug("MuJoCo: %s", text.strip())


class MujocoWorld(BatchWorld):
    """The MuJoCo world. See `BatchWorld` for the interface, the module docstring for the model."""

    def __init__(self, config: SimConfig) -> None:
        import mujoco

        super().__init__(config)
        self._mj = mujoco
        mujoco.set_mju_user_warning(_engine_warning)
        self._set_added_mass()
        self.model = mujoco.MjModel.from_xml_string(
            _mjcf(config, self.box_sizes, self.box_masses, self.box_inertias, config.start_x)
        )
        self.data = mujoco.MjData(self.model)
        self._engine_views()
        self._make_drag()
        if self.added_mass:  # the implicit drag predicts each box's speeds with its whole inertia
            M = getattr(self._drag.parts[0], "_M", None)  # equal boxes (SimConfig refuses others)
            if M is not None:
                M[2, 2] += self.added_mass
                M[3:, 3:] += np.diag(self.added_inertia)
        self._step_arrays()
        self._chain = (
            np.ascontiguousarray(self.box_sizes[:, 0]),
            np.ascontiguousarray(self.box_masses),
            np.ascontiguousarray(self._buoyancy_force[:, 2]),
        )
        # The pressure law (with or without skin friction) runs compiled; the others numpy.
        # The pressure law: the whole control step runs compiled (`kernels.control_step`), and
        # whole episodes can (`kernel_arrays`, evolution_node/episode_kernel.py).
        self._compiled_drag = self.compiled = config.compiled
        #: MuJoCo's own fluid model computes the drag (in its passive forces), not `_drag`.
        self._engine_fluid = config.drag_model in MUJOCO_FLUID_MODELS
        self._accel_all = self._rows(self._accel)
        if self._compiled_drag:
            dr = self._drag
            self._drag_args = (
                *self._drag_arrays(),
                0.5 * dr.cd * dr.rho,
                0.5 * dr.cf * dr.rho,
                dr.dt,
            )
        self.reset()

    def _engine_views(self) -> None:
        """Views into the engine's arrays, fish-major: fish k's bodies are 1 + k B ... (k+1) B;
        and the servo's unit torques and active set."""
        N, n, B = self.N, self.n, self.B
        d = self.data
        self._qpos = d.qpos.reshape(N, 7 + n)
        self._qvel = d.qvel.reshape(N, 6 + n)
        self._xfrc = d.xfrc_applied[1:]  # (N B, 6): force, torque at each COM
        self._root_com = np.arange(N).repeat(B) * B + 1  # each body's tree root
        self._qfrc_joints = d.qfrc_applied.reshape(N, 6 + n)[:, 6:]
        # Unit torques on joint j of every fish at once (the fish's mass matrices are blocks).
        self._units = np.zeros((n, N, 6 + n))
        for j in range(n):
            self._units[j, :, 6 + j] = 1.0
        self._units = self._units.reshape(n, -1)
        self._minv = np.empty_like(self._units)
        self._pinned = np.zeros(
            (N, n), dtype=bool
        )  # servo joints at the torque limit, and its sign
        self._sign = np.zeros((N, n))

    def _step_arrays(self) -> None:
        """The state, forces and servo arrays, filled in place every engine step."""
        N, n, B = self.N, self.n, self.B
        self._pos, self._v, self._w = np.zeros((N, B, 3)), np.zeros((N, B, 3)), np.zeros((N, B, 3))
        self._quat, self._R = np.zeros((N, B, 4)), np.zeros((N, B, 3, 3))
        self._q, self._qd = np.zeros((N, n)), np.zeros((N, n))
        self._F, self._T = (
            np.zeros((N * B, 3)),
            np.zeros((N * B, 3)),
        )  # reset() makes _last_drag views of them
        self._com0_step, self._vcom0_step = np.zeros((N, 3)), np.zeros((N, 3))
        self._com_new, self._vcom_new = np.zeros((N, 3)), np.zeros((N, 3))
        self._A, self._b, self._tau = np.zeros((N, n, n)), np.zeros((N, n)), np.zeros((N, n))

    # ----------------------------------------------------------------- added mass
    def _set_added_mass(self) -> None:
        """The fluid each box carries (docs/model.md, "Added mass"), strip theory times
        `added_mass`,
        as a body-frame added-mass matrix diag(0, 0, m_a; I_x, I_y, 0): a plate of chord w (the
        body's width) moving broadside (along its normal, body z) carries rho pi w^2 / 4 per
        unit length, so a box of length a carries m_a = C_a rho pi w^2 a / 4; turning about its
        length (body x) it carries I_x = C_a rho pi w^4 a / 128, and about its width (body y)
        each strip moves broadside, I_y = m_a a^2 / 12; edgewise and about its normal nothing
        (a thin plate). It is the fluid's, not a rigid body's (I_y can exceed I_x + I_z, which
        the engine refuses for a body's inertia), so all of it goes into the mass matrix each
        engine step (`_added_mass_step`)."""
        c = self.config
        a, w = float(self.box_sizes[0][0]), float(self.box_sizes[0][1])  # equal boxes
        ca, rho = float(c.added_mass), float(c.fluid_density)
        self.added_mass = ca * rho * math.pi * w * w * a / 4.0  # kg per box, broadside
        self.added_inertia = np.array(
            [ca * rho * math.pi * w**4 * a / 128.0, self.added_mass * a * a / 12.0, 0.0]
        )
        self._added_t = np.array([0.0, 0.0, self.added_mass])  # body-frame diagonal
        self._jac_fresh = np.ones(self.N, dtype=bool)  # fish with no last Jacobian (just started)
        if not self.added_mass:
            return
        N, B, nv = self.N, self.B, 6 + self.n
        # The step's arrays (`added_mass_kernels`: prepare, finish): Jacobians now
        # and at the last engine step (for Jdot), the impulses the last step ended with, the
        # turned frames' added mass, the known force, Jdot qd dt, the accelerations.
        self._am = {
            "Jp": np.zeros((N, B, 3, nv)),
            "Jr": np.zeros((N, B, 3, nv)),
            "Jp_last": np.zeros((N, B, 3, nv)),
            "Jr_last": np.zeros((N, B, 3, nv)),
            "P": np.zeros((N, B, 3)),
            "H": np.zeros((N, B, 3)),
            "Mt1": np.zeros((N, B, 3, 3)),
            "Mr1": np.zeros((N, B, 3, 3)),
            "Fk": np.zeros((N, B, 3)),
            "Bp": np.zeros((N, B, 3)),
            "Br": np.zeros((N, B, 3)),
            "qacc_free": np.zeros((N, nv)),
            "Xj": np.zeros((N, nv, self.n)),
            "reaction": np.zeros((N * B, 3)),
            # Velocity i of every fish at once, and the mass matrix's column i of every fish
            # (the fish's blocks are independent: nv products, not the dense batch matrix).
            "units": np.tile(np.eye(nv), (1, N)),
            "columns": np.zeros((nv, N * nv)),
        }

    def _added_mass_step(self, passive: bool) -> np.ndarray:
        """Joint accelerations of one engine step with the fluid's added mass
        (`_set_added_mass`) into `data.qacc`, the servo's torques included; the fluid's
        reaction force on each box (N B, 3), world frame, returned for the centre-of-mass law.

        The fluid's impulse of box b is P = R M_t R^T v and its angular impulse H = R M_r R^T w
        (v, w the box's velocity and spin, M_t, M_r the diagonals above), and the fluid pushes
        back with F = -dP/dt and the couple -dH/dt - v x P (Kirchhoff's equations of a body in
        an ideal fluid; v x P is the Munk moment that turns a plate broadside). The step takes
        each derivative between now and the step's end: there the box has turned by w dt (R')
        and moves with J qd' + dt Jdot qd (Jdot from the last engine step's Jacobian). The part
        in qdd, J^T R' M R'^T J, joins the engine's mass matrix; the rest is a known wrench.
        The servo solves its joints against that whole matrix (A = dt (M + M_a)^-1), and the
        step is integrated by the engine's own Euler step from qacc."""
        mj, m, d, c, am = self._mj, self.model, self.data, self.config, self._am
        N, n = self.N, self.n
        nv, dt = 6 + n, float(c.engine_step)
        mj.mj_fwdAcceleration(m, d)  # qfrc_smooth: bias, passive, gravity, applied wrenches
        for i in range(nv):
            mj.mj_mulM(m, d, am["columns"][i], am["units"][i])
        added_mass_kernels.added_mass_prepare(
            n, dt, self._R.reshape(-1, 3, 3), self._v.reshape(-1, 3), self._w.reshape(-1, 3),
            d.xipos, d.xpos, d.xanchor, d.xaxis, d.qvel, d.qfrc_smooth, am["columns"],
            self._added_t, self.added_inertia, am["Jp"], am["Jr"], am["Jp_last"], am["Jr_last"],
            self._jac_fresh, am["P"], am["H"], am["Mt1"], am["Mr1"], am["Fk"], am["Bp"],
            am["Br"], am["qacc_free"], am["Xj"],
        )  # fmt: skip
        tau = self._tau
        tau[:] = 0.0
        if not passive and self.motors:
            minv = np.ascontiguousarray(am["Xj"].transpose(2, 0, 1).reshape(n, N * nv))
            kernels.servo_problem(
                self._targets, self._q, d.qvel, am["qacc_free"].reshape(-1), minv,
                float(c.position_gain), self.joint_speeds, dt, self._A, self._b,
            )  # fmt: skip
            if kernels.servo_torques(
                self._A, self._b, self.torque_limits, self._pinned, self._sign, tau
            ):
                raise RuntimeError(_UNSETTLED)
        self._qfrc_joints[:] = tau
        added_mass_kernels.added_mass_finish(
            n, dt, am["qacc_free"], am["Xj"], tau, am["Jp"], am["Jr"], am["Mt1"], am["Mr1"],
            am["Fk"], am["Bp"], am["Br"], self._v.reshape(-1, 3), self._w.reshape(-1, 3),
            am["P"], am["H"], d.qacc, am["reaction"],
        )  # fmt: skip
        return am["reaction"]

    def _drag_arrays(self) -> tuple:
        """The pressure law's arrays `kernels.pressure_drag` reads: which distinct box each of
        a fish's bodies is, and of each distinct box the patch pairs' g and areas, the skin
        friction's per-patch G, normals, areas and tangential damping, and the box's mass
        matrix diagonal (`fluid.ChainDrag.stacked`)."""
        return (self._drag.shape_of, *self._drag.stacked())

    def _chain_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each box's length and mass, and its buoyancy (N, up), head first: what the compiled
        centre-of-mass law and wrenches read of the body (made once; the engine step reads
        them every step)."""
        return self._chain

    def _kernel_args(self) -> tuple[tuple, tuple]:
        """The arguments of `kernels.control_step` (engine step, divergence hold): the engine's
        and the world's arrays, gathered at every reset (the episode's targets, flags and rest
        state are new arrays then). They hold raw addresses of the model and data: a closed
        world never steps (`_control_step`)."""
        from fluidfish import native

        c, d, dr = self.config, self.data, self._drag
        s = np.zeros(kernels.S_COUNT)
        s[kernels.S_GAIN] = c.position_gain
        s[kernels.S_DT] = c.engine_step
        s[kernels.S_GRAVITY] = c.gravity
        s[kernels.S_FISH_MASS] = self.fish_mass
        s[kernels.S_RUNAWAY] = c.runaway_speed
        s[kernels.S_HALF_CD_RHO] = 0.5 * dr.cd * dr.rho
        s[kernels.S_HALF_CF_RHO] = 0.5 * dr.cf * dr.rho
        m_, d_, fns = self.model._address, d._address, native.mujoco_functions()
        flat = (self._pos.reshape(-1, 3), self._quat.reshape(-1, 4), self._v.reshape(-1, 3))
        w, R = self._w.reshape(-1, 3), self._R.reshape(-1, 3, 3)
        step = (
            m_, d_, fns, s, self.n, bool(c.com_correction), self.uniform, *self._chain_arrays(),
            self.torque_limits, self.joint_speeds,
            R, flat[2], w, self._accel_all, *self._drag_arrays(),
            self._F, self._T, self._xfrc, self._qfrc_joints,
            self._targets, self._q, d.qpos, d.qvel, d.qacc_smooth, self._minv, self._units,
            self._pinned, self._sign, self._A, self._b, self._tau,
            self._com0_step, self._vcom0_step, self._com_new, self._vcom_new,
            d.xipos, d.ximat, d.xquat, d.cvel, d.subtree_com, self._root_com,
            flat[0], flat[1], self._qd,
        )  # fmt: skip
        hold = (
            m_, d_, fns, s, self.diverged, d.qpos, d.qvel, self._start_qpos,
            self._pinned, self._sign, flat[0], flat[1], flat[2], w, self._q, self._qd, R,
            *self._rest,
        )  # fmt: skip
        return step, hold

    def kernel_arrays(self) -> dict:
        """What a compiled episode steps this world with, after `reset()`: the control step's
        arguments (`step_args`, `hold_args`) and the arrays it reads and writes in place: joint
        angles `q` and speeds `qd` (N, n), the clipped `targets` (N, n), every box's centre of
        mass `pos` (N B, 3), each fish's start x `com0x` (N,), the `diverged` flags (N,)."""
        if not self.compiled:
            raise RuntimeError(
                "this world's control step is not compiled (a fluid other than the pressure law)"
            )
        if self._closed:
            raise RuntimeError("the world is closed")
        return {
            "step_args": self._step_args,
            "hold_args": self._hold_args,
            "q": self._q,
            "qd": self._qd,
            "targets": self._targets,
            "pos": self._pos.reshape(-1, 3),
            "com0x": np.ascontiguousarray(self._com0[:, 0]),
            "diverged": self.diverged,
        }

    # ----------------------------------------------------------------- episode
    def reset(self) -> None:
        """Every fish back at the start pose, straight, at rest; step counter to 0."""
        mj = self._mj
        mj.mj_resetData(self.model, self.data)
        mj.mj_step1(self.model, self.data)
        self._start_qpos = self._qpos[0].copy()
        self._pinned[:] = False
        self._sign[:] = 0.0
        self._jac_fresh[:] = True
        self._start_episode()
        if self._compiled_drag:  # the episode's fresh arrays (targets, flags, rest state)
            self._step_args, self._hold_args = self._kernel_args()

    def _clear_last_drag(self) -> None:
        """The last step's drag is a view of the buffers the engine step fills: zeroed."""
        self._F[:] = 0.0
        self._T[:] = 0.0
        self._last_drag, self._last_drag_torque = (
            self._F.reshape(self.N, self.B, 3),
            self._T.reshape(self.N, self.B, 3),
        )

    def set_velocity(
        self, linear=(0.0, 0.0, 0.0), angular=(0.0, 0.0, 0.0), joint_velocities=None
    ) -> None:
        """Give every fish a base velocity (m/s, rad/s, world) and joint speeds (rad/s); the
        joint angles are kept (see `PyBulletWorld.set_velocity`)."""
        lin, ang, qd = self._velocities(linear, angular, joint_velocities)
        R0 = self._R[:, 0]
        self._qvel[:, :3] = lin
        self._qvel[:, 3:6] = np.einsum(
            "nji,nj->ni", R0, ang
        )  # a free joint's spin is in body axes
        self._qvel[:, 6:] = qd
        self._jac_fresh[:] = True
        self._mj.mj_step1(self.model, self.data)
        self._read_state()

    def _hold_at_start(self, held: np.ndarray) -> None:
        """Put the fish `held` back at the start pose, at rest, in the engine."""
        self._qpos[held] = self._start_qpos
        self._qvel[held] = 0.0
        self._pinned[held] = False
        self._sign[held] = 0.0
        self._jac_fresh[held] = True
        self._mj.mj_step1(self.model, self.data)

    # ----------------------------------------------------------------- stepping
    def _control_step(self, passive: bool, fluid: bool) -> None:
        """The whole control step in one compiled call (`kernels.control_step`) for the default
        fluid; the other fluids step engine step by engine step (`_engine_step`)."""
        if not self._compiled_drag:
            return super()._control_step(passive, fluid)
        if self._closed:  # the kernels would step freed memory
            raise RuntimeError("the world is closed")
        unsettled, _ = kernels.control_step(
            self.config.substeps, passive, fluid, self._step_args, self._hold_args
        )
        if unsettled:
            raise RuntimeError(_UNSETTLED)

    def _engine_step(self, passive: bool, fluid: bool) -> None:
        """One engine step: fluid forces, servo, integrate, state, centre-of-mass law."""
        c, mj, m, d = self.config, self._mj, self.model, self.data
        F, T = self._F, self._T
        if fluid:
            R, v, w = self._R.reshape(-1, 3, 3), self._v.reshape(-1, 3), self._w.reshape(-1, 3)
            if self._compiled_drag:
                kernels.pressure_drag(R, v, w, self._accel_all, *self._drag_args, F, T)
            else:
                F[:], T0 = self._drag.forces(R, v, w, self._accel_all)
                T[:] = 0.0 if T0 is None else T0
            # MuJoCo maps each body's wrench to every dof of the model (a dense J^T f, zeros for
            # the other fish): one NaN would poison them all (0 x NaN). A fish whose forces are
            # not finite is diverging; it gets none, and is flagged and held after this step.
            kernels.wrenches(F, T, self._chain_arrays()[2], self._xfrc, self.B)
        else:
            F[:] = 0.0
            T[:] = 0.0
            self._xfrc[:] = 0.0
        if self._engine_fluid and not fluid:  # MuJoCo's own fluid forces (from mj_step1) off
            d.qfrc_passive[:] = 0.0
        self._qfrc_joints[:] = 0.0  # (the servo's free step must not hold the last torques)
        if not passive and self.motors and not self.added_mass:
            self._qfrc_joints[:] = self._servo()  # non-finite torques come back as 0
        if c.com_correction:
            kernels.centres_of_mass(
                self._pos.reshape(-1, 3),
                self._v.reshape(-1, 3),
                self.B,
                self.box_masses,
                self.fish_mass,
                self.uniform,
                self._com0_step,
                self._vcom0_step,
            )
        external = self._xfrc
        if self._engine_fluid:  # + the engine's fluid force on each fish: for a free-floating
            # tree, the free joint's translational dofs of qfrc_passive are the sum of the forces
            # on its bodies, world frame (their Jacobian is the identity)
            external = self._xfrc.copy()
            external[:: self.B, :3] += d.qfrc_passive.reshape(self.N, 6 + self.n)[:, :3]
        if self.added_mass:  # the step's accelerations with the fluid's, the engine's Euler
            reaction = self._added_mass_step(passive)
            external = external.copy()
            external[:, :3] += reaction
            mj.mj_Euler(m, d)
        else:
            mj.mj_step2(m, d)
        if c.com_correction:  # the new centres from qpos/qvel, the base shifted, then kinematics
            lengths, masses, _ = self._chain_arrays()
            kernels.fish_centres(
                d.qpos, d.qvel, self.n, lengths, masses, self.fish_mass, self.uniform,
                self._com_new, self._vcom_new,
            )  # fmt: skip
            kernels.com_law(
                self._com0_step,
                self._vcom0_step,
                self._com_new,
                self._vcom_new,
                external,
                float(c.gravity),
                float(c.engine_step),
                self.fish_mass,
                self.B,
                d.qpos,
                d.qvel,
                self.n,
            )
        mj.mj_step1(m, d)
        self._read_state()

    def _servo(self) -> np.ndarray:
        """Joint torques (N, n), N m: the velocity motor under the torque limit (module docstring),
        solved exactly fish by fish (`kernels.servo_torques`: an active set started from the
        joints at the limit last engine step)."""
        mj, m, d, c = self._mj, self.model, self.data, self.config
        mj.mj_fwdAcceleration(m, d)  # qacc_smooth: the step without motors
        mj.mj_solveM(m, d, self._minv, self._units)
        kernels.servo_problem(
            self._targets,
            self._q,
            d.qvel,
            d.qacc_smooth,
            self._minv,
            float(c.position_gain),
            self.joint_speeds,
            float(c.engine_step),
            self._A,
            self._b,
        )
        if kernels.servo_torques(
            self._A, self._b, self.torque_limits, self._pinned, self._sign, self._tau
        ):
            raise RuntimeError(_UNSETTLED)
        return self._tau

    def _read_state(self) -> None:
        """Every box's pose and velocity at its centre of mass, world frame, from the engine's
        kinematics (`mj_step1` ran on the current state), into the world's arrays."""
        d = self.data
        kernels.read_state(
            d.xipos,
            d.ximat,
            d.xquat,
            d.cvel,
            d.subtree_com,
            self._root_com,
            d.qpos,
            d.qvel,
            self.n,
            self._pos.reshape(-1, 3),
            self._R.reshape(-1, 3, 3),
            self._quat.reshape(-1, 4),
            self._v.reshape(-1, 3),
            self._w.reshape(-1, 3),
            self._q,
            self._qd,
        )

    def close(self) -> None:
        """Free the engine's data (idempotent)."""
        if not self._closed:
            self.model = self.data = None
            self._qpos = self._qvel = self._xfrc = None
            self._closed = True
