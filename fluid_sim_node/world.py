"""The world of a batch of flat fish in a fluid (buoyancy + quadratic drag), whatever the engine:
the shared base `BatchWorld` of the engines' worlds (`pybullet_world.PyBulletWorld`,
`mujoco_world.MujocoWorld`; `engines.open_world` opens the one a config names).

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

import numpy as np

from .config import SimConfig
from .fluid import ChainDrag

__all__ = ["BatchWorld"]


class BatchWorld:
    """A batch of `config.batch_size` fish of `config.joints` joints, stepped together: what every
    engine's world shares (the control step, divergence, the observations). An engine subclass
    builds the fish and implements `_engine_step`, `_read_state`, `_hold_at_start`, `reset`,
    `set_velocity` and `close`; `engines.open_world(config)` picks the subclass of `config.engine`.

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

    #: Whether the engine runs whole control steps compiled, without the GIL (MujocoWorld).
    compiled = False

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.n = config.joints
        self.N = config.batch_size
        self.B = self.n + 1
        self._closed = False
        # The body: the built-in fish as its own URDF, or robot_description's (config.body).
        self.body = body = config.body
        self.joint_names = body.joint_names
        # Each joint's servo from its <limit>: torque (N m), speed cap (rad/s), target range.
        self.torque_limits = np.array([j.effort for j in body.joints])
        self.joint_speeds = np.array([j.velocity for j in body.joints])
        self.joint_lower = np.array([j.lower for j in body.joints])
        self.joint_upper = np.array([j.upper for j in body.joints])
        self.motors = bool(self.torque_limits.max() > 0)
        self.uniform = body.uniform  # equal boxes: today's arithmetic, bit for bit
        sizes = np.array(body.sizes, dtype=float)  # (B, 3) full extents, m
        self.box_sizes = sizes
        sx, sy, sz = sizes[:, 0], sizes[:, 1], sizes[:, 2]
        self.box_volumes = sx * sy * sz  # m^3
        self.box_masses = config.rho_body * self.box_volumes  # kg
        self.fish_mass = (
            self.B * float(self.box_masses[0]) if self.uniform else float(self.box_masses.sum())
        )
        # Principal inertia of a uniform box, body axes, kg m^2 (an engine may set its own).
        self.box_inertias = (
            self.box_masses[:, None]
            / 12.0
            * np.stack([sy * sy + sz * sz, sx * sx + sz * sz, sx * sx + sy * sy], axis=1)
        )
        # Known acceleration of each body during a step: gravity plus buoyancy (paper eq. 1),
        # (B, 3) a box.
        self._buoyancy_force = np.zeros((self.B, 3))
        self._buoyancy_force[:, 2] = config.fluid_density * self.box_volumes * config.gravity
        self._accel = (
            np.array([0.0, 0.0, -config.gravity]) + self._buoyancy_force / self.box_masses[:, None]
        )

    @property
    def box_mass(self) -> float:
        """The mass of one box, kg: equal boxes only (the built-in fish)."""
        if not self.uniform:
            raise ValueError("the boxes of this body differ: use box_masses")
        return float(self.box_masses[0])

    @property
    def box_inertia(self) -> np.ndarray:
        """The principal inertia of one box, kg m^2: equal boxes only."""
        if not self.uniform:
            raise ValueError("the boxes of this body differ: use box_inertias")
        return self.box_inertias[0]

    def _rows(self, per_box: np.ndarray) -> np.ndarray:
        """A (B, ...) array per box as rows of every fish's bodies, fish-major (N B, ...)."""
        return np.ascontiguousarray(np.tile(per_box, (self.N,) + (1,) * (per_box.ndim - 1)))

    def _make_drag(self) -> None:
        """The fluid of the built fish (after the engine fixed `box_inertias`)."""
        c = self.config
        self._drag = ChainDrag(
            self.box_sizes,
            self.box_masses,
            self.box_inertias,
            c.fluid_density,
            c.drag_coefficient,
            c.engine_step,
            c.drag_model,
            c.face_patches,
            c.skin_friction,
        )

    def _start_episode(self) -> None:
        """The bookkeeping of reset(), after the engine put every fish at the start pose."""
        self.steps_taken = 0
        self.diverged = np.zeros(self.N, dtype=bool)
        self._targets = np.zeros((self.N, self.n))
        self._read_state()
        # One fish at the start pose, at rest (every fish starts there): a diverged fish's state.
        self._rest = [
            a[0].copy()
            for a in (self._pos, self._quat, self._v, self._w, self._q, self._qd, self._R)
        ]
        self._clear_last_drag()
        self._com0 = self.com_position().copy()

    def _clear_last_drag(self) -> None:
        """No drag yet this episode (what fluid_forces() reports before the first step)."""
        self._last_drag = np.zeros((self.N, self.B, 3))
        self._last_drag_torque = np.zeros((self.N, self.B, 3))

    def step(
        self, targets: np.ndarray | None = None, passive: bool = False, fluid: bool = True
    ) -> None:
        """Advance one control step with joint angle targets (N, n) in rad (clipped to the limit).

        The engine takes `substeps` steps of time_step / substeps; the servo law and the fluid
        forces are recomputed from the state at the start of each. passive=True switches the
        motors off (free joints) for this step; fluid=False leaves out buoyancy and drag (bare
        engine with motors, for the benchmark's baseline).
        """
        if targets is not None:
            targets = np.asarray(targets, dtype=float).reshape(self.N, self.n)
            if not np.all(np.isfinite(targets)):
                raise ValueError("joint targets must be finite")
            # Each joint's range (the built-in fish's: +-radians(target_limit_deg)); in place:
            # the kernels hold the array.
            self._targets[:] = np.clip(targets, self.joint_lower, self.joint_upper)
        self._control_step(passive, fluid)
        self.steps_taken += 1

    def _control_step(self, passive: bool, fluid: bool) -> None:
        """`substeps` engine steps from the targets set, then the divergence check (an engine may
        run the whole of it compiled: `MujocoWorld`)."""
        for _ in range(self.config.substeps):
            self._engine_step(passive, fluid)
        self._check_divergence()

    def _velocities(self, linear, angular, joint_velocities):
        """`set_velocity`'s arguments as arrays over the fish: base linear (N, 3) and angular
        (N, 3) velocity, joint speeds (N, n) (zero when not given)."""
        lin = np.broadcast_to(np.asarray(linear, dtype=float), (self.N, 3))
        ang = np.broadcast_to(np.asarray(angular, dtype=float), (self.N, 3))
        if joint_velocities is None:
            return lin, ang, np.zeros((self.N, self.n))
        return (
            lin,
            ang,
            np.broadcast_to(np.asarray(joint_velocities, dtype=float), (self.N, self.n)),
        )

    def _check_divergence(self) -> None:
        """Mark fish whose state is non-finite or faster than `runaway_speed` as diverged, and
        hold every diverged fish at the start pose, at rest: its bodies are independent of the
        others' (no contacts), so the rest of the batch goes on unchanged."""
        # The usual case first, in a few array operations: everything finite, nobody near the
        # limit (a NaN anywhere fails both tests and takes the full check).
        speed2 = np.einsum("nbi,nbi->nb", self._v, self._v)
        if (
            not self.diverged.any()
            and speed2.max() < 0.98 * self.config.runaway_speed**2
            and np.isfinite(self._pos.sum() + self._w.sum() + self._q.sum() + self._qd.sum())
        ):
            return
        finite = (
            np.isfinite(self._pos).all(axis=(1, 2))
            & np.isfinite(self._v).all(axis=(1, 2))
            & np.isfinite(self._w).all(axis=(1, 2))
            & np.isfinite(self._q).all(axis=1)
            & np.isfinite(self._qd).all(axis=1)
        )
        with np.errstate(invalid="ignore"):
            fast = ~(np.linalg.norm(self._v, axis=2).max(axis=1) <= self.config.runaway_speed)
        self.diverged |= ~finite | fast
        if not self.diverged.any():
            return
        self._put_at_start(np.flatnonzero(self.diverged))

    def _put_at_start(self, fish: np.ndarray) -> None:
        """The fish `fish` at the start pose, at rest, in the engine and in the world's rows."""
        self._hold_at_start(fish)
        # Only these fish's rows change: re-reading every fish would round the others' state
        # differently from a world without them (measured: 2e-16 m at the first step).
        for arr, rest in zip(
            (self._pos, self._quat, self._v, self._w, self._q, self._qd, self._R), self._rest
        ):
            arr[fish] = rest

    def restart(self, fish) -> None:
        """Start the episode of the fish `fish` (indices) again, the others going on: each at the
        start pose, at rest, its divergence flag cleared (the vector environment's autoreset).
        The start is every fish's, so its forward displacement counts from 0 again."""
        fish = np.asarray(fish, dtype=int).reshape(-1)
        if fish.size:
            self._put_at_start(fish)
            self.diverged[fish] = False
            self._targets[fish] = 0.0

    def _com_shift(
        self, com0: np.ndarray, vcom0: np.ndarray, external: np.ndarray | None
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
            accel = accel + external.sum(axis=1) / self.fish_mass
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
        """Whole fish's centre of mass (N, 3), m (equal boxes: the mean of theirs)."""
        if self.uniform:
            return self._pos.sum(axis=1) / self.B  # = mean(axis=1) bit for bit, less overhead
        return self._weighted(self._pos)

    def com_velocity(self) -> np.ndarray:
        """Whole fish's centre-of-mass velocity (N, 3), m/s."""
        if self.uniform:
            return self._v.sum(axis=1) / self.B
        return self._weighted(self._v)

    def _weighted(self, per_box: np.ndarray) -> np.ndarray:
        """The mass-weighted mean over each fish's boxes (N, 3), summed box by box in order, as
        the compiled kernels sum it: each fish's the same in any batch (a BLAS sum over the
        batch would round by its size)."""
        total = self.box_masses[0] * per_box[:, 0]
        for b in range(1, self.B):
            total = total + self.box_masses[b] * per_box[:, b]
        return total / self.fish_mass

    def forward_displacement(self) -> np.ndarray:
        """x(t) of paper eq. 11 (N,), m: COM displacement along the head's initial direction
        (+x)."""
        return self.com_position()[:, 0] - self._com0[:, 0]

    def kinetic_energy(self) -> np.ndarray:
        """Kinetic energy of each fish (N,), J: translation plus rotation of every box."""
        w_body = np.einsum("nbji,nbj->nbi", self._R, self._w)
        if self.uniform:
            m = self.box_mass
            lin = 0.5 * m * np.einsum("nbi,nbi->n", self._v, self._v)
            rot = 0.5 * np.einsum("nbi,i,nbi->n", w_body, self.box_inertia, w_body)
            return lin + rot
        lin = 0.5 * np.einsum("b,nbi,nbi->n", self.box_masses, self._v, self._v)
        rot = 0.5 * np.einsum("nbi,bi,nbi->n", w_body, self.box_inertias, w_body)
        return lin + rot

    def __enter__(self) -> "BatchWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
