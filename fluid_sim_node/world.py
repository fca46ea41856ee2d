"""A PyBullet world holding a batch of flat fish in a fluid (buoyancy + quadratic drag).

The physics object answers named questions (`joint_angles()`, `body_velocities()`,
`forward_displacement()`, ...); episodes and tasks never touch engine ids.

Frames and conventions
----------------------
World: z up, gravity -z. Every fish starts straight and level with its centre of mass at the
origin, its head (box 0) towards +x, so forward displacement is x(t) = (c(t) - c(0)) . e_x with
c the whole fish's centre of mass. All fish of a batch share that start (collisions off): a fish
in a batch then follows bit for bit the trajectory it follows alone (a start elsewhere would
round its positions differently). Joint i (0 = behind the head) joins box i and box i+1 about the
body's y axis; a positive angle bends the part behind it upward (+z; right-hand rule about +y
turns -x towards +z).
"""
from __future__ import annotations

import math

import os

import numpy as np


def _import_pybullet():
    """Import pybullet without its "pybullet build time" banner on stderr (it would break the
    one-line error messages of the CLI and pollute node logs)."""
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


pb = _import_pybullet()

from .config import SimConfig
from .fluid import DragIntegrator, quat_to_matrix

__all__ = ["BatchWorld", "FishWorld", "open_world"]


class BatchWorld:
    """A batch of `config.batch_size` fish of `config.joints` joints, stepped together: what every
    engine's world shares (the control step, divergence, the observations). An engine subclass
    builds the fish and implements `_engine_step`, `_read_state`, `_hold_at_start`, `reset`,
    `set_velocity` and `close`; `open_world(config)` picks the subclass of `config.engine`.

    Observation (after `reset()` and every `step()`), arrays over fish N, bodies B = n+1, joints n:

    ===========================  ==============  ======================================
    method                       shape           unit
    ===========================  ==============  ======================================
    joint_angles()               (N, n)          rad
    joint_velocities()           (N, n)          rad/s
    body_positions()             (N, B, 3)       m, centre of mass, world
    body_orientations()          (N, B, 4)       quaternion (x, y, z, w)
    body_velocities()            (N, B, 3)       m/s, centre of mass, world
    body_angular_velocities()    (N, B, 3)       rad/s, world
    fluid_forces()               3 x (N, B, 3)   N / N / N m: buoyancy, drag, drag torque
    diverged                     (N,)            bool: the fish's physics diverged this episode
    com_position(), com_velocity (N, 3)          m, m/s: whole fish
    forward_displacement()       (N,)            m, x(t) of paper eq. 11
    ===========================  ==============  ======================================
    """

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.n = config.joints
        self.N = config.batch_size
        self.B = self.n + 1
        self._closed = False
        sx, sy, sz = config.box_size
        self.box_volume = sx * sy * sz                    # m^3
        self.box_mass = config.rho_body * self.box_volume  # kg
        # Principal inertia of a uniform box, body axes, kg m^2 (an engine may set its own).
        self.box_inertia = self.box_mass / 12.0 * np.array([sy * sy + sz * sz, sx * sx + sz * sz, sx * sx + sy * sy])
        # Known acceleration of each body during a step: gravity plus buoyancy (paper eq. 1).
        self._buoyancy_force = np.array([0.0, 0.0, config.fluid_density * self.box_volume * config.gravity])
        self._accel = np.array([0.0, 0.0, -config.gravity]) + self._buoyancy_force / self.box_mass

    def _make_drag(self) -> None:
        """The fluid of the built fish (after the engine fixed `box_inertia`)."""
        c = self.config
        self._drag = DragIntegrator(c.box_size, self.box_mass, self.box_inertia, c.fluid_density,
                                    c.drag_coefficient, c.engine_step, c.drag_model, c.face_patches,
                                    c.skin_friction)

    def _start_episode(self) -> None:
        """The bookkeeping of reset(), after the engine put every fish at the start pose."""
        self.steps_taken = 0
        self.diverged = np.zeros(self.N, dtype=bool)
        self._targets = np.zeros((self.N, self.n))
        self._read_state()
        # One fish at the start pose, at rest (every fish starts there): a diverged fish's state.
        self._rest = [a[0].copy() for a in (self._pos, self._quat, self._v, self._w, self._q, self._qd, self._R)]
        self._clear_last_drag()
        self._com0 = self.com_position().copy()

    def _clear_last_drag(self) -> None:
        """No drag yet this episode (what fluid_forces() reports before the first step)."""
        self._last_drag = np.zeros((self.N, self.B, 3))
        self._last_drag_torque = np.zeros((self.N, self.B, 3))

    def step(self, targets: np.ndarray | None = None, passive: bool = False, fluid: bool = True) -> None:
        """Advance one control step with joint angle targets (N, n) in rad (clipped to the limit).

        The engine takes `substeps` steps of time_step / substeps; the servo law and the fluid
        forces are recomputed from the state at the start of each. passive=True switches the
        motors off (free joints) for this step; fluid=False leaves out buoyancy and drag (bare
        engine with motors, for the benchmark's baseline).
        """
        c = self.config
        if targets is not None:
            targets = np.asarray(targets, dtype=float).reshape(self.N, self.n)
            if not np.all(np.isfinite(targets)):
                raise ValueError("joint targets must be finite")
            limit = math.radians(c.target_limit_deg)
            self._targets = np.clip(targets, -limit, limit)
        for _ in range(c.substeps):
            self._engine_step(passive, fluid)
        self.steps_taken += 1
        self._check_divergence()

    def _check_divergence(self) -> None:
        """Mark fish whose state is non-finite or faster than `runaway_speed` as diverged, and
        hold every diverged fish at the start pose, at rest: its bodies are independent of the
        others' (no contacts), so the rest of the batch goes on unchanged."""
        # The usual case first, in a few array operations: everything finite, nobody near the
        # limit (a NaN anywhere fails both tests and takes the full check).
        speed2 = np.einsum("nbi,nbi->nb", self._v, self._v)
        if (not self.diverged.any() and speed2.max() < 0.98 * self.config.runaway_speed ** 2
                and np.isfinite(self._pos.sum() + self._w.sum() + self._q.sum() + self._qd.sum())):
            return
        finite = np.isfinite(self._pos).all(axis=(1, 2)) & np.isfinite(self._v).all(axis=(1, 2)) \
            & np.isfinite(self._w).all(axis=(1, 2)) & np.isfinite(self._q).all(axis=1) & np.isfinite(self._qd).all(axis=1)
        with np.errstate(invalid="ignore"):
            fast = ~(np.linalg.norm(self._v, axis=2).max(axis=1) <= self.config.runaway_speed)
        self.diverged |= ~finite | fast
        if not self.diverged.any():
            return
        held = np.flatnonzero(self.diverged)
        self._hold_at_start(held)
        # Only the held fish's rows change: re-reading every fish would round the others' state
        # differently from a world without the diverged fish (measured: 2e-16 m at the first step).
        for arr, rest in zip((self._pos, self._quat, self._v, self._w, self._q, self._qd, self._R), self._rest):
            arr[held] = rest

    def _com_shift(self, com0: np.ndarray, vcom0: np.ndarray, external: np.ndarray | None
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Put each fish's centre of mass where Newton's second law takes it over the step.

        Integrating in joint coordinates (PyBullet's Featherstone; MuJoCo's too) moves the centre
        of mass of a body that only changes its shape, first order in the step: a 2 Hz flapping
        fish in vacuum drifts ~40 mm in 5 s at 1/60 s, as far as it swims. The whole fish's
        centre of mass obeys M dv_c/dt = sum of the external forces (buoyancy, drag, gravity;
        the motors are internal) exactly, so it is integrated here with the engine's own
        semi-implicit Euler, v_c' = v_c + dt F/M, c' = c + dt v_c', and every body is shifted
        (position and linear velocity) by the difference (dc, dv), each (N, 3), returned for the
        engine to shift its base by. A uniform shift changes neither the
        shape, the orientation nor the angular momentum about the centre of mass.
        """
        dt = self.config.engine_step
        accel = np.array([0.0, 0.0, -self.config.gravity])
        if external is not None:
            accel = accel + external.sum(axis=1) / (self.B * self.box_mass)
        v_target = vcom0 + dt * accel
        dv = v_target - self.com_velocity()
        dc = com0 + dt * v_target - self.com_position()
        self._pos += dc[:, None, :]
        self._v += dv[:, None, :]
        return dc, dv

    # ----------------------------------------------------------------- observation
    def joint_angles(self) -> np.ndarray:
        """Relative joint angles theta (N, n), rad."""
        return self._q.copy()

    def joint_velocities(self) -> np.ndarray:
        """Joint angular velocities omega (N, n), rad/s."""
        return self._qd.copy()

    def body_positions(self) -> np.ndarray:
        """Centre of mass of every body (N, B, 3), m, world frame."""
        return self._pos.copy()

    def body_orientations(self) -> np.ndarray:
        """Orientation of every body (N, B, 4), quaternion (x, y, z, w)."""
        return self._quat.copy()

    def body_velocities(self) -> np.ndarray:
        """Centre-of-mass velocity of every body (N, B, 3), m/s, world frame."""
        return self._v.copy()

    def body_angular_velocities(self) -> np.ndarray:
        """Angular velocity of every body (N, B, 3), rad/s, world frame."""
        return self._w.copy()

    def fluid_forces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Buoyancy (N,B,3) N, drag (N,B,3) N, drag torque about the COM (N,B,3) N m, last step."""
        buoy = np.broadcast_to(self._buoyancy_force, (self.N, self.B, 3)).copy()
        return buoy, self._last_drag.copy(), self._last_drag_torque.copy()

    def com_position(self) -> np.ndarray:
        """Whole fish's centre of mass (N, 3), m (all boxes weigh the same)."""
        return self._pos.sum(axis=1) / self.B       # = mean(axis=1) bit for bit, without its overhead

    def com_velocity(self) -> np.ndarray:
        """Whole fish's centre-of-mass velocity (N, 3), m/s."""
        return self._v.sum(axis=1) / self.B

    def forward_displacement(self) -> np.ndarray:
        """x(t) of paper eq. 11 (N,), m: COM displacement along the head's initial direction (+x)."""
        return self.com_position()[:, 0] - self._com0[:, 0]

    def kinetic_energy(self) -> np.ndarray:
        """Kinetic energy of each fish (N,), J: translation plus rotation of every box."""
        m = self.box_mass
        lin = 0.5 * m * np.einsum("nbi,nbi->n", self._v, self._v)
        w_body = np.einsum("nbji,nbj->nbi", self._R, self._w)
        rot = 0.5 * np.einsum("nbi,i,nbi->n", w_body, self.box_inertia, w_body)
        return lin + rot

    def __enter__(self) -> "BatchWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class FishWorld(BatchWorld):
    """The PyBullet world (`engine` = pybullet, the default). See `BatchWorld`."""

    def __init__(self, config: SimConfig) -> None:
        super().__init__(config)
        self._client = pb.connect(pb.DIRECT)
        self._build()
        self._make_drag()
        self.reset()

    # ----------------------------------------------------------------- building
    def _build(self) -> None:
        c, cid = self.config, self._client
        pb.resetSimulation(physicsClientId=cid)
        pb.setGravity(0, 0, -c.gravity, physicsClientId=cid)
        pb.setPhysicsEngineParameter(fixedTimeStep=c.engine_step, numSubSteps=0,
                                     deterministicOverlappingPairs=1, physicsClientId=cid)
        sx, sy, sz = c.box_size
        half = [sx / 2, sy / 2, sz / 2]
        base_shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        # Link frames sit on the hinge; the box (and its centre of mass) half a box behind it.
        link_shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half,
                                             collisionFramePosition=[-sx / 2, 0, 0], physicsClientId=cid)
        head_x = c.body_length / 2 - sx / 2
        self._bodies: list[int] = []
        n = self.n
        for _ in range(self.N):
            body = pb.createMultiBody(
                baseMass=self.box_mass, baseCollisionShapeIndex=base_shape,
                basePosition=[head_x, 0, 0], baseOrientation=[0, 0, 0, 1],
                linkMasses=[self.box_mass] * n, linkCollisionShapeIndices=[link_shape] * n,
                linkVisualShapeIndices=[-1] * n,
                linkPositions=[[-sx / 2, 0, 0]] + [[-sx, 0, 0]] * (n - 1),
                linkOrientations=[[0, 0, 0, 1]] * n,
                linkInertialFramePositions=[[-sx / 2, 0, 0]] * n,
                linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
                linkParentIndices=list(range(n)), linkJointTypes=[pb.JOINT_REVOLUTE] * n,
                linkJointAxis=[[0, 1, 0]] * n, physicsClientId=cid)
            pb.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=cid)
            for link in range(-1, n):
                # PyBullet damps every link by default (0.04): that would swamp the air results.
                pb.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                                  maxJointVelocity=1000.0, physicsClientId=cid)
                if link >= 0:
                    pb.setCollisionFilterGroupMask(body, link, 0, 0, physicsClientId=cid)
            self._bodies.append(body)
        # The engine's own inertia of the box (the same as the base class's, to rounding).
        self.box_inertia = np.array(pb.getDynamicsInfo(self._bodies[0], -1, physicsClientId=cid)[2])
        self._joint_ids = list(range(n))
        self._links = [(body, j - 1) for body in self._bodies for j in range(self.B)]   # -1 = head
        self._start_state = pb.saveState(physicsClientId=cid)
        self._start_pose = ([head_x, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])

    # ----------------------------------------------------------------- episode
    def reset(self) -> None:
        """Every fish back at the start pose, straight, at rest; step counter to 0."""
        pb.restoreState(self._start_state, physicsClientId=self._client)
        self._start_episode()

    def set_velocity(self, linear=(0.0, 0.0, 0.0), angular=(0.0, 0.0, 0.0),
                     joint_velocities=None) -> None:
        """Give every fish a base velocity (m/s, rad/s, world) and joint speeds (rad/s).

        An initial condition for experiments and tests (coasting, energy decay); the joint angles
        are kept.
        """
        cid = self._client
        lin = np.broadcast_to(np.asarray(linear, dtype=float), (self.N, 3))
        ang = np.broadcast_to(np.asarray(angular, dtype=float), (self.N, 3))
        qd = (np.zeros((self.N, self.n)) if joint_velocities is None
              else np.broadcast_to(np.asarray(joint_velocities, dtype=float), (self.N, self.n)))
        for k, body in enumerate(self._bodies):
            pb.resetBaseVelocity(body, lin[k].tolist(), ang[k].tolist(), physicsClientId=cid)
            for j in range(self.n):
                pb.resetJointState(body, j, self._q[k, j], qd[k, j], physicsClientId=cid)
        self._read_state()

    def _hold_at_start(self, held: np.ndarray) -> None:
        """Put the fish `held` back at the start pose, at rest, in the engine."""
        cid = self._client
        start = self._start_pose
        for k in held:
            body = self._bodies[k]
            pb.resetBasePositionAndOrientation(body, start[0], start[1], physicsClientId=cid)
            pb.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
            for j in range(self.n):
                pb.resetJointState(body, j, 0.0, 0.0, physicsClientId=cid)
            pb.getLinkStates(body, self._joint_ids, computeForwardKinematics=1, physicsClientId=cid)
        self._apply_at[held] = self._rest[0]

    def _engine_step(self, passive: bool, fluid: bool) -> None:
        """One engine step: servo, fluid forces, stepSimulation, state, centre-of-mass law."""
        c, cid = self.config, self._client
        # The servo: commanded speed = gain x angle error, capped, tracked under a torque limit.
        speed = np.clip(c.position_gain * (self._targets - self._q), -c.max_joint_speed, c.max_joint_speed)
        torque = 0.0 if passive else c.torque_limit
        forces = [torque] * self.n
        ids, mode = self._joint_ids, pb.VELOCITY_CONTROL
        for body, target in zip(self._bodies, speed.tolist()):
            pb.setJointMotorControlArray(body, ids, mode, targetVelocities=target, forces=forces,
                                         physicsClientId=cid)
        external = self._apply_fluid_forces() if fluid else None
        if c.com_correction:
            com0, vcom0 = self.com_position(), self.com_velocity()
        pb.stepSimulation(physicsClientId=cid)
        self._read_state(after_step=True)
        if c.com_correction:
            self._correct_com(com0, vcom0, external)

    def _correct_com(self, com0: np.ndarray, vcom0: np.ndarray, external: np.ndarray | None) -> None:
        """The centre-of-mass law (`_com_shift`), the base moved in the engine."""
        self._com_shift(com0, vcom0, external)
        cid = self._client
        base_pos, base_v = self._pos[:, 0].tolist(), self._v[:, 0].tolist()
        quat, w = self._quat[:, 0].tolist(), self._w[:, 0].tolist()
        for k, body in enumerate(self._bodies):
            pb.resetBasePositionAndOrientation(body, base_pos[k], quat[k], physicsClientId=cid)
            pb.resetBaseVelocity(body, base_v[k], w[k], physicsClientId=cid)
        # resetBasePositionAndOrientation refreshes the links' cached transforms (measured: with
        # the pre-step points the straight coasting fish starts to bend), so the next step's
        # link forces go at the current centres of mass.
        self._apply_at = self._pos.copy()

    def _apply_fluid_forces(self) -> np.ndarray:
        """Buoyancy and drag for this engine step, from the state at its start, handed to the
        engine; returns the external force on every body (N, B, 3), N."""
        cid = self._client
        shape = (self.N * self.B, 3)
        F, T = self._drag.forces(self._R.reshape(-1, 3, 3), self._v.reshape(shape),
                                 self._w.reshape(shape), np.broadcast_to(self._accel, shape))
        total = F + self._buoyancy_force
        self._last_drag = F.reshape(self.N, self.B, 3)
        self._last_drag_torque = (np.zeros(shape) if T is None else T).reshape(self.N, self.B, 3)
        pos = self._apply_at.reshape(shape)
        world, apply = pb.WORLD_FRAME, pb.applyExternalForce
        if T is None:
            for (body, link), f, p in zip(self._links, total.tolist(), pos.tolist()):
                apply(body, link, f, p, world, physicsClientId=cid)
        else:   # a force at the COM plus a couple for the drag torque: two forces per box
            d, f = _couples(T)
            half = 0.5 * total
            plus_f, minus_f = (half + f).tolist(), (half - f).tolist()
            plus_p, minus_p = (pos + d).tolist(), (pos - d).tolist()
            for (body, link), f1, p1, f2, p2 in zip(self._links, plus_f, plus_p, minus_f, minus_p):
                apply(body, link, f1, p1, world, physicsClientId=cid)
                apply(body, link, f2, p2, world, physicsClientId=cid)
        return total.reshape(self.N, self.B, 3)

    def _read_state(self, after_step: bool = False) -> None:
        """Read each fish's base pose, base twist and joint states (3 engine calls a fish) and
        derive every box's pose and velocity by forward kinematics, vectorised over the batch.

        Why not getLinkStates: the engine calls and the per-element copies cost more than the
        physics step itself; the chain's kinematics are exact and cheap (all hinges share the
        base's y axis). `test_world_state_matches_the_engine` checks them against PyBullet's.
        """
        cid, N, n = self._client, self.N, self.n
        base, twist, joints = [], [], []
        ids = self._joint_ids
        for body in self._bodies:
            base.append(pb.getBasePositionAndOrientation(body, physicsClientId=cid))
            twist.append(pb.getBaseVelocity(body, physicsClientId=cid))
            joints.append([js[:2] for js in pb.getJointStates(body, ids, physicsClientId=cid)])
        p0 = np.array([b[0] for b in base])
        q0 = np.array([b[1] for b in base])
        v0 = np.array([t[0] for t in twist])
        w0 = np.array([t[1] for t in twist])
        js = np.array(joints).reshape(N, n, 2)
        q, qd = js[:, :, 0].copy(), js[:, :, 1].copy()
        R0 = quat_to_matrix(q0)
        ex, ey, ez = R0[:, :, 0], R0[:, :, 1], R0[:, :, 2]
        phi = np.cumsum(q, axis=1)                     # each box's pitch relative to the head
        phid = np.cumsum(qd, axis=1)
        c, s = np.cos(phi), np.sin(phi)
        half_c, half_s = np.cos(phi / 2), np.sin(phi / 2)
        box = self.config.box_size[0]
        pos = np.empty((N, self.B, 3))
        quat = np.empty((N, self.B, 4))
        v = np.empty((N, self.B, 3))
        w = np.empty((N, self.B, 3))
        R = np.empty((N, self.B, 3, 3))
        pos[:, 0], quat[:, 0], v[:, 0], w[:, 0], R[:, 0] = p0, q0, v0, w0, R0
        hinge = p0 - 0.5 * box * ex
        arms = []                                      # hinge -> base COM offsets, for velocities
        x1, y1, z1, w1 = q0[:, 0], q0[:, 1], q0[:, 2], q0[:, 3]
        for j in range(n):
            axis_x = c[:, j, None] * ex - s[:, j, None] * ez       # box j+1's axes, world
            axis_z = s[:, j, None] * ex + c[:, j, None] * ez
            com = hinge - 0.5 * box * axis_x
            arms.append(hinge)
            hc, hs = half_c[:, j], half_s[:, j]                    # q0 * (0, sin, 0, cos)
            quat[:, j + 1, 0] = x1 * hc - z1 * hs
            quat[:, j + 1, 1] = w1 * hs + y1 * hc
            quat[:, j + 1, 2] = x1 * hs + z1 * hc
            quat[:, j + 1, 3] = w1 * hc - y1 * hs
            # v = v0 + w0 x (com - p0) + sum_i qd_i ey x (com - hinge_i)
            vel = v0 + _cross(w0, com - p0)
            for i in range(j + 1):
                vel = vel + qd[:, i, None] * _cross(ey, com - arms[i])
            pos[:, j + 1], v[:, j + 1] = com, vel
            w[:, j + 1] = w0 + phid[:, j, None] * ey
            R[:, j + 1, :, 0], R[:, j + 1, :, 1], R[:, j + 1, :, 2] = axis_x, ey, axis_z
            hinge = hinge - box * axis_x
        # Where the engine believes each box's centre of mass is. applyExternalForce on a link
        # takes the torque arm from the link's cached transform, which stepSimulation leaves at
        # the pose *before* the step (measured: equal to the previous state to 1e-16); a force
        # applied at the true COM would then add a spurious torque. So link forces are applied
        # at the cached point (the previous state), the head's at its current one (not cached).
        if after_step:
            self._apply_at = self._pos.copy()
            self._apply_at[:, 0] = pos[:, 0]
        else:   # after a reset the cache is refreshed: it equals the current state
            for body in self._bodies:
                pb.getLinkStates(body, ids, computeForwardKinematics=1, physicsClientId=cid)
            self._apply_at = pos.copy()
        self._pos, self._quat, self._v, self._w, self._q, self._qd = pos, quat, v, w, q, qd
        self._R = R

    def close(self) -> None:
        """Disconnect from the engine (idempotent)."""
        if not self._closed:
            pb.disconnect(physicsClientId=self._client)
            self._closed = True

def open_world(config: SimConfig) -> BatchWorld:
    """The world of `config` on its engine (`config.engine`): `FishWorld` (PyBullet) or
    `mjworld.MujocoWorld`."""
    if config.engine == "mujoco":
        from .mjworld import MujocoWorld
        return MujocoWorld(config)
    return FishWorld(config)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N,3) arrays (np.cross costs ~40 us a call in its axis handling)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _couples(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For torques T (B,3), offsets d and forces f with (+f at +d) and (-f at -d) making torque T.

    2 d x f = T with d perpendicular to T; |d| = 5 cm (any length works). Zero torque gives zero.
    Row-wise arithmetic throughout: np.cross and np.linalg.norm cost more than the fluid itself.
    """
    t2 = (T * T).sum(axis=1)
    along_x = T[:, 0] * T[:, 0] >= 0.81 * t2            # T within ~26 deg of x: use y instead
    axis = np.zeros_like(T)
    axis[:, 0] = ~along_x
    axis[:, 1] = along_x
    d = _cross(T, axis)
    norm = np.sqrt((d * d).sum(axis=1))
    scale = np.divide(0.05, norm, out=np.zeros_like(norm), where=norm > 0)
    d *= scale[:, None]
    return d, _cross(T, d) / (2 * 0.05 ** 2)
