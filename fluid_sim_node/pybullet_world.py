"""The PyBullet world (`engine` = pybullet, the design's named engine and the nodes' default):
the batch of fish as PyBullet multibodies, one per fish, in one DIRECT client. See
`world.BatchWorld` for the frames, the observations and what every engine shares.
"""

from __future__ import annotations

import os

import numpy as np

from .config import SimConfig
from .fluid import quat_to_matrix
from .world import BatchWorld

__all__ = ["PyBulletWorld"]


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


class PyBulletWorld(BatchWorld):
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
        pb.setPhysicsEngineParameter(
            fixedTimeStep=c.engine_step,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
            physicsClientId=cid,
        )
        sizes, masses = self.box_sizes.tolist(), self.box_masses.tolist()
        lengths = [size[0] for size in sizes]
        shapes = [  # the head's frame at its box's centre; a link's on its hinge, the box behind
            pb.createCollisionShape(
                pb.GEOM_BOX,
                halfExtents=[x / 2 for x in size],
                collisionFramePosition=[0, 0, 0] if b == 0 else [-size[0] / 2, 0, 0],
                physicsClientId=cid,
            )
            for b, size in enumerate(sizes)
        ]
        head_x = c.start_x
        self._bodies: list[int] = []
        n = self.n
        for _ in range(self.N):
            body = pb.createMultiBody(
                baseMass=masses[0],
                baseCollisionShapeIndex=shapes[0],
                basePosition=[head_x, 0, 0],
                baseOrientation=[0, 0, 0, 1],
                linkMasses=masses[1:],
                linkCollisionShapeIndices=shapes[1:],
                linkVisualShapeIndices=[-1] * n,
                linkPositions=[[-lengths[0] / 2, 0, 0]] + [[-x, 0, 0] for x in lengths[1:-1]],
                linkOrientations=[[0, 0, 0, 1]] * n,
                linkInertialFramePositions=[[-x / 2, 0, 0] for x in lengths[1:]],
                linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
                linkParentIndices=list(range(n)),
                linkJointTypes=[pb.JOINT_REVOLUTE] * n,
                linkJointAxis=[[0, 1, 0]] * n,
                physicsClientId=cid,
            )
            self._undamped_and_apart(body)
            self._bodies.append(body)
        # The engine's own inertia of each box (the same as the base class's, to rounding).
        self.box_inertias = np.array(
            [
                pb.getDynamicsInfo(self._bodies[0], link, physicsClientId=cid)[2]
                for link in range(-1, n)
            ]
        )
        self._lengths = lengths
        self._forces = self.torque_limits.tolist()
        self._buoyancy_rows = self._rows(self._buoyancy_force)
        self._accel_rows = self._rows(self._accel)
        self._joint_ids = list(range(n))
        self._links = [(body, j - 1) for body in self._bodies for j in range(self.B)]  # -1 = head
        self._start_state = pb.saveState(physicsClientId=cid)
        self._start_pose = ([head_x, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])

    def _undamped_and_apart(self, body: int) -> None:
        """No default damping on any link (PyBullet damps every link by 0.04: that would swamp
        the air results), and no collisions (the fish of a batch overlap at the start)."""
        cid = self._client
        pb.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=cid)
        for link in range(-1, self.n):
            pb.changeDynamics(
                body,
                link,
                linearDamping=0.0,
                angularDamping=0.0,
                jointDamping=0.0,
                maxJointVelocity=1000.0,
                physicsClientId=cid,
            )
            if link >= 0:
                pb.setCollisionFilterGroupMask(body, link, 0, 0, physicsClientId=cid)

    # ----------------------------------------------------------------- episode
    def reset(self) -> None:
        """Every fish back at the start pose, straight, at rest; step counter to 0."""
        pb.restoreState(self._start_state, physicsClientId=self._client)
        self._start_episode()

    def set_velocity(
        self, linear=(0.0, 0.0, 0.0), angular=(0.0, 0.0, 0.0), joint_velocities=None
    ) -> None:
        """Give every fish a base velocity (m/s, rad/s, world) and joint speeds (rad/s).

        An initial condition for experiments and tests (coasting, energy decay); the joint angles
        are kept.
        """
        cid = self._client
        lin, ang, qd = self._velocities(linear, angular, joint_velocities)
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
            pb.getLinkStates(
                body, self._joint_ids, computeForwardKinematics=1, physicsClientId=cid
            )
        self._apply_at[held] = self._rest[0]

    def _engine_step(self, passive: bool, fluid: bool) -> None:
        """One engine step: servo, fluid forces, stepSimulation, state, centre-of-mass law."""
        c, cid = self.config, self._client
        # The servo: commanded speed = gain x angle error, capped, tracked under a torque limit.
        speed = np.clip(
            c.position_gain * (self._targets - self._q), -self.joint_speeds, self.joint_speeds
        )
        forces = [0.0] * self.n if passive else self._forces
        ids, mode = self._joint_ids, pb.VELOCITY_CONTROL
        for body, target in zip(self._bodies, speed.tolist()):
            pb.setJointMotorControlArray(
                body, ids, mode, targetVelocities=target, forces=forces, physicsClientId=cid
            )
        external = self._apply_fluid_forces() if fluid else None
        if c.com_correction:
            com0, vcom0 = self.com_position(), self.com_velocity()
        pb.stepSimulation(physicsClientId=cid)
        self._read_state(after_step=True)
        if c.com_correction:
            self._correct_com(com0, vcom0, external)

    def _correct_com(
        self, com0: np.ndarray, vcom0: np.ndarray, external: np.ndarray | None
    ) -> None:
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
        F, T = self._drag.forces(
            self._R.reshape(-1, 3, 3),
            self._v.reshape(shape),
            self._w.reshape(shape),
            self._accel_rows,
        )
        total = F + self._buoyancy_rows
        self._last_drag = F.reshape(self.N, self.B, 3)
        self._last_drag_torque = (np.zeros(shape) if T is None else T).reshape(self.N, self.B, 3)
        pos = self._apply_at.reshape(shape)
        world, apply = pb.WORLD_FRAME, pb.applyExternalForce
        if T is None:
            for (body, link), f, p in zip(self._links, total.tolist(), pos.tolist()):
                apply(body, link, f, p, world, physicsClientId=cid)
        else:  # a force at the COM plus a couple for the drag torque: two forces per box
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
        phi = np.cumsum(q, axis=1)  # each box's pitch relative to the head
        phid = np.cumsum(qd, axis=1)
        c, s = np.cos(phi), np.sin(phi)
        half_c, half_s = np.cos(phi / 2), np.sin(phi / 2)
        lengths = self._lengths
        pos = np.empty((N, self.B, 3))
        quat = np.empty((N, self.B, 4))
        v = np.empty((N, self.B, 3))
        w = np.empty((N, self.B, 3))
        R = np.empty((N, self.B, 3, 3))
        pos[:, 0], quat[:, 0], v[:, 0], w[:, 0], R[:, 0] = p0, q0, v0, w0, R0
        hinge = p0 - 0.5 * lengths[0] * ex
        arms = []  # hinge -> base COM offsets, for velocities
        x1, y1, z1, w1 = q0[:, 0], q0[:, 1], q0[:, 2], q0[:, 3]
        for j in range(n):
            axis_x = c[:, j, None] * ex - s[:, j, None] * ez  # box j+1's axes, world
            axis_z = s[:, j, None] * ex + c[:, j, None] * ez
            box = lengths[j + 1]
            com = hinge - 0.5 * box * axis_x
            arms.append(hinge)
            hc, hs = half_c[:, j], half_s[:, j]  # q0 * (0, sin, 0, cos)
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
        else:  # after a reset the cache is refreshed: it equals the current state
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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N,3) arrays (np.cross costs ~40 us a call in its axis
    handling)."""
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
    along_x = T[:, 0] * T[:, 0] >= 0.81 * t2  # T within ~26 deg of x: use y instead
    axis = np.zeros_like(T)
    axis[:, 0] = ~along_x
    axis[:, 1] = along_x
    d = _cross(T, axis)
    norm = np.sqrt((d * d).sum(axis=1))
    scale = np.divide(0.05, norm, out=np.zeros_like(norm), where=norm > 0)
    d *= scale[:, None]
    return d, _cross(T, d) / (2 * 0.05**2)
