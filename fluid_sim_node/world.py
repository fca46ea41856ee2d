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

__all__ = ["FishWorld", "PhysicsError"]


class PhysicsError(RuntimeError):
    """The simulation produced a non-finite or runaway state."""


class FishWorld:
    """A batch of `config.batch_size` fish of `config.joints` joints, stepped together.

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
    com_position(), com_velocity (N, 3)          m, m/s: whole fish
    forward_displacement()       (N,)            m, x(t) of paper eq. 11
    ===========================  ==============  ======================================
    """

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.n = config.joints
        self.N = config.batch_size
        self.B = self.n + 1
        self._client = pb.connect(pb.DIRECT)
        self._closed = False
        sx, sy, sz = config.box_size
        self.box_volume = sx * sy * sz                    # m^3
        self.box_mass = config.rho_body * self.box_volume  # kg
        self._build()
        self._drag = DragIntegrator(config.box_size, self.box_mass, self.box_inertia,
                                    config.fluid_density, config.drag_coefficient,
                                    config.time_step, config.drag_model, config.face_patches)
        # Known acceleration of each body during a step: gravity plus buoyancy (paper eq. 1).
        self._buoyancy_force = np.array([0.0, 0.0, config.fluid_density * self.box_volume * config.gravity])
        self._accel = np.array([0.0, 0.0, -config.gravity]) + self._buoyancy_force / self.box_mass
        self.reset()

    # ----------------------------------------------------------------- building
    def _build(self) -> None:
        c, cid = self.config, self._client
        pb.resetSimulation(physicsClientId=cid)
        pb.setGravity(0, 0, -c.gravity, physicsClientId=cid)
        pb.setPhysicsEngineParameter(fixedTimeStep=c.time_step, numSubSteps=0,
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
        self.box_inertia = np.array(pb.getDynamicsInfo(self._bodies[0], -1, physicsClientId=cid)[2])
        self._joint_ids = list(range(n))
        self._start_state = pb.saveState(physicsClientId=cid)

    # ----------------------------------------------------------------- episode
    def reset(self) -> None:
        """Every fish back at the start pose, straight, at rest; step counter to 0."""
        pb.restoreState(self._start_state, physicsClientId=self._client)
        self.steps_taken = 0
        self._targets = np.zeros((self.N, self.n))
        self._read_state()
        self._last_drag = np.zeros((self.N, self.B, 3))
        self._last_drag_torque = np.zeros((self.N, self.B, 3))
        self._com0 = self.com_position().copy()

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

    def step(self, targets: np.ndarray | None = None, passive: bool = False, fluid: bool = True) -> None:
        """Advance one time step with joint angle targets (N, n) in rad (clipped to the limit).

        passive=True switches the motors off (free joints) for this step; fluid=False leaves out
        buoyancy and drag (bare engine with motors, for the benchmark's baseline).
        """
        c, cid = self.config, self._client
        if targets is not None:
            targets = np.asarray(targets, dtype=float).reshape(self.N, self.n)
            if not np.all(np.isfinite(targets)):
                raise ValueError("joint targets must be finite")
            limit = math.radians(c.target_limit_deg)
            self._targets = np.clip(targets, -limit, limit)
        # The servo: commanded speed = gain x angle error, capped, tracked under a torque limit.
        speed = np.clip(c.position_gain * (self._targets - self._q), -c.max_joint_speed, c.max_joint_speed)
        torque = 0.0 if passive else c.torque_limit
        forces = [torque] * self.n
        if not fluid:
            for k, body in enumerate(self._bodies):
                pb.setJointMotorControlArray(body, self._joint_ids, pb.VELOCITY_CONTROL,
                                             targetVelocities=speed[k].tolist(), forces=forces,
                                             physicsClientId=cid)
            pb.stepSimulation(physicsClientId=cid)
            self.steps_taken += 1
            self._read_state()
            return
        # Fluid forces from the state at the start of the step.
        shape = (self.N * self.B, 3)
        F, T = self._drag.forces(self._R.reshape(-1, 3, 3), self._v.reshape(shape),
                                 self._w.reshape(shape), np.broadcast_to(self._accel, shape))
        total = F + self._buoyancy_force
        self._last_drag = F.reshape(self.N, self.B, 3)
        self._last_drag_torque = (np.zeros(shape) if T is None else T).reshape(self.N, self.B, 3)
        pos = self._pos.reshape(shape)
        world = pb.WORLD_FRAME
        if T is not None:
            couple_points, couple_forces = _couples(T)
        total_l = total.tolist()
        pos_l = pos.tolist()
        for k, body in enumerate(self._bodies):
            pb.setJointMotorControlArray(body, self._joint_ids, pb.VELOCITY_CONTROL,
                                         targetVelocities=speed[k].tolist(), forces=forces,
                                         physicsClientId=cid)
            for j in range(self.B):
                i = k * self.B + j
                link = j - 1
                if T is None:
                    pb.applyExternalForce(body, link, total_l[i], pos_l[i], world, physicsClientId=cid)
                else:
                    half = total[i] * 0.5
                    d, f = couple_points[i], couple_forces[i]
                    pb.applyExternalForce(body, link, (half + f).tolist(), (pos[i] + d).tolist(), world,
                                          physicsClientId=cid)
                    pb.applyExternalForce(body, link, (half - f).tolist(), (pos[i] - d).tolist(), world,
                                          physicsClientId=cid)
        pb.stepSimulation(physicsClientId=cid)
        self.steps_taken += 1
        self._read_state()
        if not (np.all(np.isfinite(self._v)) and np.all(np.isfinite(self._pos))):
            raise PhysicsError(f"non-finite state after step {self.steps_taken}")

    def _read_state(self) -> None:
        cid, N, B, n = self._client, self.N, self.B, self.n
        pos = np.empty((N, B, 3))
        quat = np.empty((N, B, 4))
        v = np.empty((N, B, 3))
        w = np.empty((N, B, 3))
        q = np.empty((N, n))
        qd = np.empty((N, n))
        for k, body in enumerate(self._bodies):
            p0, o0 = pb.getBasePositionAndOrientation(body, physicsClientId=cid)
            v0, w0 = pb.getBaseVelocity(body, physicsClientId=cid)
            pos[k, 0], quat[k, 0], v[k, 0], w[k, 0] = p0, o0, v0, w0
            for j, s in enumerate(pb.getLinkStates(body, self._joint_ids, computeLinkVelocity=1,
                                                   physicsClientId=cid), start=1):
                pos[k, j], quat[k, j], v[k, j], w[k, j] = s[0], s[1], s[6], s[7]
            for j, s in enumerate(pb.getJointStates(body, self._joint_ids, physicsClientId=cid)):
                q[k, j], qd[k, j] = s[0], s[1]
        self._pos, self._quat, self._v, self._w, self._q, self._qd = pos, quat, v, w, q, qd
        self._R = quat_to_matrix(quat)

    # ----------------------------------------------------------------- observation
    def joint_angles(self) -> np.ndarray:
        """Relative joint angles theta (N, n), rad."""
        return self._q.copy()

    def joint_velocities(self) -> np.ndarray:
        """Joint angular velocities omega (N, n), rad/s."""
        return self._qd.copy()

    def joint_targets(self) -> np.ndarray:
        """The joint targets in force (N, n), rad, after clipping."""
        return self._targets.copy()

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
        return self._pos.mean(axis=1)

    def com_velocity(self) -> np.ndarray:
        """Whole fish's centre-of-mass velocity (N, 3), m/s."""
        return self._v.mean(axis=1)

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

    def close(self) -> None:
        """Disconnect from the engine (idempotent)."""
        if not self._closed:
            pb.disconnect(physicsClientId=self._client)
            self._closed = True

    def __enter__(self) -> "FishWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _couples(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For torques T (B,3), offsets d and forces f with (+f at +d) and (-f at -d) making torque T.

    2 d x f = T with d perpendicular to T; |d| = 5 cm (any length works). Zero torque gives zero.
    """
    axis = np.where(np.abs(T[:, :1]) < 0.9 * np.linalg.norm(T, axis=1, keepdims=True),
                    np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    d = np.cross(T, axis)
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.divide(d, norm, out=np.zeros_like(d), where=norm > 0) * 0.05
    f = np.cross(T, d) / (2 * 0.05 ** 2)
    return d, f
