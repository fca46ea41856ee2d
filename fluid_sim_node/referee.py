"""The referee: the same flat fish in MuJoCo, for cross-engine checks and the benchmark's peer.

The referee is not the `mujoco` engine (`mujoco_world.MujocoWorld`) and shares no code with it but
the MuJoCo library: it is a second, independent writing of the model, checked against both
engines at a small time step. It builds the fish of a `SimConfig` (n + 1 equal boxes,
hinges about the body's y axis at the box edges, free base), and drives its joints with the
same servo law as the PyBullet fish (commanded speed = gain x angle error, capped, under the
torque limit) through MuJoCo's own velocity actuators. Its fluid is either

- ``"pressure"``: the per-patch normal pressure law of `fluid.py`, written here again
  independently (a loop over faces and patches, applied explicitly through `mj_applyFT` at a
  small time step, so no linearly implicit integration is shared with the code under test); or
- ``"mujoco"``: MuJoCo's built-in inertia-box fluid model (`<option density=...>`), used by the
  benchmark as the peer that costs nothing in Python; or
- ``"none"``: vacuum, to measure the integrator's drift of the centre of mass.

Gravity and buoyancy cancel for a neutrally buoyant fish; the referee leaves both out, so it
needs body density = fluid density.
"""

from __future__ import annotations

import math

import numpy as np

from .config import SimConfig

__all__ = ["MujocoFish"]


def _mjcf(c: SimConfig, dt: float, builtin_fluid: bool) -> str:
    sx, sy, sz = c.box_size
    rho = c.rho_body
    fluid = (
        f'density="{c.fluid_density}" viscosity="0"'
        if builtin_fluid
        else 'density="0" viscosity="0"'
    )
    bodies, close = "", ""
    for j in range(c.joints):
        # Child COM a box behind its parent's, the hinge on their shared edge.
        bodies += (
            f'<body name="b{j + 1}" pos="{-sx} 0 0">'
            f'<joint name="j{j}" type="hinge" axis="0 1 0" pos="{sx / 2} 0 0" damping="0" '
            'armature="0"/>'
            f'<geom type="box" size="{sx / 2} {sy / 2} {sz / 2}" density="{rho}"/>'
        )
        close += "</body>"
    speed = c.max_joint_speed
    acts = "".join(
        f'<velocity joint="j{j}" kv="{{kv}}" ctrlrange="{-speed} {speed}" forcelimited="true" '
        f'forcerange="{-c.torque_limit} {c.torque_limit}"/>'
        for j in range(c.joints)
    )
    return (
        f'<mujoco><option timestep="{dt}" gravity="0 0 0" integrator="implicitfast" {fluid}>'
        f'<flag contact="disable"/></option><worldbody>'
        f'<body name="b0" pos="0 0 0"><freejoint/>'
        f'<geom type="box" size="{sx / 2} {sy / 2} {sz / 2}" density="{rho}"/>'
        f"{bodies}{close}</body></worldbody><actuator>{acts}</actuator></mujoco>"
    )


class MujocoFish:
    """One fish of `config` in MuJoCo at time step `dt` (a divisor of the control step).

    `run(targets)` plays joint targets (steps, n) in rad, one row per control step of
    config.time_step, and returns the whole fish's centre-of-mass positions (steps + 1, 3).
    """

    def __init__(
        self, config: SimConfig, dt: float, fluid: str = "pressure", kv: float = 1.0
    ) -> None:
        import mujoco

        if abs(config.rho_body - config.fluid_density) > 1e-9 * config.fluid_density:
            raise ValueError(
                "the referee needs a neutrally buoyant fish (body density = fluid density)"
            )
        ratio = config.time_step / dt
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"referee time step {dt} s does not divide the control step {config.time_step} s"
            )
        if fluid not in ("pressure", "mujoco", "none"):
            raise ValueError(f"unknown referee fluid {fluid!r}")
        self.mj = mujoco
        self.config, self.fluid, self.substeps = config, fluid, int(round(ratio))
        self.model = mujoco.MjModel.from_xml_string(
            _mjcf(config, dt, fluid == "mujoco").replace("{kv}", str(kv))
        )
        self.data = mujoco.MjData(self.model)
        self.bodies = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"b{i}")
            for i in range(config.joints + 1)
        ]
        self.mass = np.array([self.model.body_mass[b] for b in self.bodies])
        self._patches = self._face_patches(config)

    @staticmethod
    def _face_patches(c: SimConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centres (P,3), outward normals (P,3), areas (P,) of every patch, body axes: k x k a
        face."""
        half = np.array(c.box_size) / 2
        k = c.face_patches
        centres, normals, areas = [], [], []
        for axis in range(3):
            u, v = [a for a in range(3) if a != axis]
            area = (2 * half[u]) * (2 * half[v]) / k**2
            for sign in (1.0, -1.0):
                for i in range(k):
                    for j in range(k):
                        centre = np.zeros(3)
                        centre[axis] = sign * half[axis]
                        centre[u] = -half[u] + (i + 0.5) * 2 * half[u] / k
                        centre[v] = -half[v] + (j + 0.5) * 2 * half[v] / k
                        normal = np.zeros(3)
                        normal[axis] = sign
                        centres.append(centre)
                        normals.append(normal)
                        areas.append(area)
        return np.array(centres), np.array(normals), np.array(areas)

    def com(self) -> np.ndarray:
        """The whole fish's centre of mass, m, world."""
        pos = np.array([self.data.xipos[b] for b in self.bodies])
        return (self.mass[:, None] * pos).sum(axis=0) / self.mass.sum()

    def _apply_pressure(self) -> None:
        """F = -1/2 C_D rho a (u.n)^2 n on every patch moving into the fluid, explicitly."""
        mj, m, d, c = self.mj, self.model, self.data, self.config
        d.qfrc_applied[:] = 0.0
        vel = np.zeros(6)
        q = 0.5 * c.drag_coefficient * c.fluid_density
        centres, normals, areas = self._patches
        for b in self.bodies:
            mj.mj_objectVelocity(
                m, d, mj.mjtObj.mjOBJ_BODY, b, vel, 0
            )  # (w, v) world axes, at the COM
            w, v = vel[:3], vel[3:]
            R = d.ximat[b].reshape(3, 3)
            r, n = centres @ R.T, normals @ R.T  # world axes
            un = np.einsum("pi,pi->p", v + np.cross(w, r), n)
            f = -(q * areas * np.where(un > 0, un * un, 0.0))[:, None] * n
            mj.mj_applyFT(
                m,
                d,
                f.sum(axis=0),
                np.cross(r, f).sum(axis=0),
                d.xipos[b].copy(),
                b,
                d.qfrc_applied,
            )

    def run(self, targets: np.ndarray) -> np.ndarray:
        """Play joint targets (steps, n) rad from rest; the centre of mass (steps + 1, 3), m."""
        mj, m, d, c = self.mj, self.model, self.data, self.config
        mj.mj_resetData(m, d)
        mj.mj_forward(m, d)
        limit = math.radians(c.target_limit_deg)
        targets = np.clip(np.asarray(targets, dtype=float), -limit, limit)
        out = [self.com()]
        qadr = [
            m.jnt_qposadr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, f"j{j}")]
            for j in range(c.joints)
        ]
        for row in targets:
            for _ in range(self.substeps):
                d.ctrl[:] = np.clip(
                    c.position_gain * (row - d.qpos[qadr]), -c.max_joint_speed, c.max_joint_speed
                )
                if self.fluid == "pressure":
                    self._apply_pressure()
                mj.mj_step(m, d)
            out.append(self.com())
        return np.array(out)
