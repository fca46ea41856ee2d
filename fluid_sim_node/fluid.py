"""Fluid forces on rigid boxes: buoyancy (paper eq. 1) and quadratic drag (paper eq. 2).

Pure numpy, no engine: every function takes arrays over a batch of B bodies.

Drag models
-----------
``pressure`` (the default)
    The physical reading of "the area projected perpendicular to the flow", face by face (as
    Sims 1994 and MuJoCo's inertia-box model do). Each face is cut into k x k patches; a patch of
    area a and outward normal n whose centre moves with u = v + w x r (r from the centre of mass)
    *into* the fluid (u.n > 0) feels a pressure force along its normal,

        F = -1/2 C_D rho a (u.n)^2 n            at the patch centre.

    A plate moving across itself feels the full force, one sliding along itself none: that
    anisotropy is what lets undulation push a body forward. For translation along a face
    normal the sum is eq. 2 exactly (S = the leading face's area). An optional tangential skin
    friction, F_t = -1/2 C_f rho a |u_t| u_t on every patch (both sides of a plate are wetted),
    has its own coefficient `skin_friction`, default 0.
``paper``
    Eq. 2 literally, one force per body at its centre of mass, opposite to the body's velocity:
    F_D = -1/2 C_D rho S |v| v, S = A_x|u_x| + A_y|u_y| + A_z|u_z| (u = v/|v| in body axes).
    Kept as the paper's control. It cannot propel a free, neutrally buoyant chain: a force
    always along -v brakes a plate sliding along its surface exactly as hard as one moving
    across it, so no stroke of the body makes a net forward force (measured in PyBullet and
    MuJoCo alike: a travelling wave moves about -3 mm in 5 s).

``mujoco-box``, ``mujoco-ellipsoid``
    MuJoCo's own fluid models, computed by the engine in its passive forces (the MuJoCo world
    only; nothing here). The inertia-box model is the pressure law's translation term exactly
    (-1/2 rho A_i |v_i| v_i per body axis, C_D = 1: it is given C_D x rho as its medium, so that
    its drag has the paper's C_D) and the exact integral of the pressure law for pure rotation
    about each axis, applied separately (no cross terms: docs/model.md, "MuJoCo's fluid
    models"). The
    ellipsoid model (the box's inscribed ellipsoid, the fluid's own density) adds slender drag,
    Kutta and Magnus lift and the velocity-dependent added-mass terms; its blunt-drag
    coefficient is set to 2 C_D / pi so that a plate moving broadside feels eq. 2 exactly, its
    other coefficients are MuJoCo's defaults. Both are explicit in the engine step (the engine
    integrates them as forces of the step's start), which this fish's drag allows at 1/240 s
    (docs/model.md).

Integration (why not simply F(v))
---------------------------------
Applied explicitly, quadratic drag reverses a light body's velocity in one step once
(k/m)|v| dt > 1, which a 1 cm plate in water passes below 1 m/s at dt = 1/60 s. Here drag acts
as a damping c(v) >= 0 evaluated at the velocity v the step starts with, and is integrated
implicitly together with the step's known acceleration a (gravity + buoyancy):

    m v' = m (v + a dt) - c(v) v' dt,   i.e.   v' = (v + a dt) / (1 + c(v) dt / m).

Coasting (a = 0) this is v / (1 + (k/m)|v| dt): the *exact* solution of dv/dt = -(k/m)|v| v
over the step. At a terminal velocity (v' = v) it gives c(v) v = m a, i.e. exactly
v_t = sqrt(m a / k). Both hold at any step size. Drag only scales the step's velocity down by
1/(1 + c dt/m): it never flips or grows it, and the kinetic energy never increases (an SPD mass
and a PSD damping: |x'|_M <= |x + a dt|_M). For the pressure model the damping of a patch acts
along its normal only, c_p n n^T (plus c_f (I - n n^T) for skin friction), mapped to the body's
twist x = (v, w) by u_p = G_p x: the 6x6 damping D = sum_p G_p^T c_p n n^T G_p is positive
semi-definite, and the solve is over linear and angular velocity together.

This beats the three schemes DESIGN.md weighs: exact decay then gravity (terminal velocity
6.8 % fast), fully implicit Euler with c(v') (coasting 13-19 % too slow to decay) and symmetric
splitting (coasting exact, terminal velocity sqrt(v_t^2 + (a dt/2)^2): 0.2 % off for a heavy
plate, but 5 % for a plate of half the fluid's density, which rises with a = g).
The engine is given the force that makes its step end at v': F = m (v' - (v + a dt)) / dt; it
adds gravity, buoyancy and the joint constraints itself.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "box_face_areas",
    "projected_area",
    "face_patches",
    "drag_force_paper",
    "drag_wrench_pressure",
    "DragIntegrator",
    "ChainDrag",
    "quat_to_matrix",
]


def box_face_areas(size) -> np.ndarray:
    """Areas (A_x, A_y, A_z) in m^2 of the faces normal to x, y, z of a box of full extents
    size."""
    sx, sy, sz = (float(s) for s in size)
    return np.array([sy * sz, sx * sz, sx * sy])


def projected_area(size, u_body: np.ndarray) -> np.ndarray:
    """Area in m^2 of a box projected on the plane normal to the unit flow direction u (body axes).

    u_body has shape (..., 3); returns shape (...).
    """
    return np.abs(np.asarray(u_body, dtype=float)) @ box_face_areas(size)


def face_patches(size, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Patch centres (P,3), outward normals (P,3) and areas (P,) of a box's faces, body axes.

    Each of the 6 faces is cut into k x k equal patches, P = 6 k^2.
    """
    half = np.asarray(size, dtype=float) / 2.0
    # Patch centre offsets in (-1, 1) along the face's two in-plane axes.
    grid = (np.arange(k) + 0.5) / k * 2.0 - 1.0
    centres, normals, areas = [], [], []
    for axis in range(3):
        a, b = [i for i in range(3) if i != axis]
        area = 4.0 * half[a] * half[b] / (k * k)
        for sign in (1.0, -1.0):
            for ga in grid:
                for gb in grid:
                    c = np.zeros(3)
                    c[axis] = sign * half[axis]
                    c[a] = ga * half[a]
                    c[b] = gb * half[b]
                    n = np.zeros(3)
                    n[axis] = sign
                    centres.append(c)
                    normals.append(n)
                    areas.append(area)
    return np.array(centres), np.array(normals), np.array(areas)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (...,3,3) from quaternions (...,4) in PyBullet's (x, y, z, w) order."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def drag_force_paper(
    v_world: np.ndarray, R: np.ndarray, size, rho: float, cd: float
) -> np.ndarray:
    """Instantaneous paper-model drag force (B,3) in N for COM velocities v (B,3), rotations R
    (B,3,3)."""
    v_body = np.einsum("bji,bj->bi", R, v_world)
    s_times_speed = np.abs(v_body) @ box_face_areas(size)  # S |v|
    return -0.5 * cd * rho * s_times_speed[:, None] * v_world


def drag_wrench_pressure(
    v_world: np.ndarray,
    w_world: np.ndarray,
    R: np.ndarray,
    size,
    k: int,
    rho: float,
    cd: float,
    cf: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Instantaneous pressure-model drag force (B,3) in N and torque about the COM (B,3) in N m.

    v_world, w_world: (B,3) COM velocity and angular velocity; R: (B,3,3) body rotations;
    cf: skin-friction coefficient of the optional tangential term.
    """
    r, n, a = face_patches(size, k)
    v_b = np.einsum("bji,bj->bi", R, v_world)
    w_b = np.einsum("bji,bj->bi", R, w_world)
    u = v_b[:, None, :] + np.cross(w_b[:, None, :], r[None])  # (B,P,3)
    un = np.einsum("bpi,pi->bp", u, n)
    f = -0.5 * cd * rho * (a * np.maximum(un, 0.0) ** 2)[..., None] * n[None]  # (B,P,3)
    if cf:
        ut = u - un[..., None] * n[None]
        f = f - 0.5 * cf * rho * (a * np.linalg.norm(ut, axis=-1))[..., None] * ut
    F_b = f.sum(axis=1)
    T_b = np.cross(r[None], f).sum(axis=1)
    return np.einsum("bij,bj->bi", R, F_b), np.einsum("bij,bj->bi", R, T_b)


class DragIntegrator:
    """Turns the bodies' state into the drag force (and torque) the engine must apply this step.

    All bodies are equal boxes of full extents `size`, mass `mass` (kg) and principal inertia
    `inertia` (kg m^2, body axes); `dt` is the engine step the forces are held over. See the
    module docstring for the scheme.
    """

    def __init__(
        self,
        size,
        mass: float,
        inertia,
        rho: float,
        cd: float,
        dt: float,
        model: str = "pressure",
        face_patches_per_edge: int = 2,
        cf: float = 0.0,
    ) -> None:
        self.size = tuple(float(s) for s in size)
        self.mass = float(mass)
        self.inertia = np.asarray(inertia, dtype=float)
        self.rho, self.cd, self.cf, self.dt, self.model = (
            float(rho),
            float(cd),
            float(cf),
            float(dt),
            model,
        )
        self.areas = box_face_areas(self.size)
        if model == "pressure":
            r, n, a = face_patches(self.size, face_patches_per_edge)
            # Opposite faces share their patch centres' in-plane offsets and a patch feels a
            # force only when it leads (u.n > 0), so the pair (+n, -n) of each position folds
            # into one signed normal component un = u.n of the + face: its damping is
            # c = 1/2 C_D rho a |un| along n whichever side leads. Halves the work.
            plus = n.sum(axis=1) > 0
            n_plus, self._a_pair = n[plus], a[plus]
            # Normal velocity of a patch: un = n.(v + w x r) = g . x with x = (v, w) in body
            # axes and g = (n, r x n). The two patches of a pair differ by a face offset along
            # n, which adds nothing to r x n: one g per pair, and un- = -un+.
            self._g = np.concatenate([n_plus, np.cross(r[plus], n_plus)], axis=1)  # (Q,6)
            self._gg = np.einsum("qi,qj->qij", self._g, self._g)  # (Q,6,6)
            # Skin friction (used where cf > 0; the compiled drag reads them always):
            # u_p = G_p x, G_p = [I, -[r_p]x]; tangential damping G_p^T (I - n n^T) G_p.
            G = np.zeros((len(a), 3, 6))
            G[:, :, :3] = np.eye(3)
            for p, (rx, ry, rz) in enumerate(r):
                G[p, :, 3:] = -np.array([[0, -rz, ry], [rz, 0, -rx], [-ry, rx, 0]])
            tang = np.eye(3)[None] - np.einsum("pi,pj->pij", n, n)
            self._G, self._n_all, self._a_all = G, n, a
            self._Ht = np.einsum("pki,pkl,plj->pij", G, tang, G)
            self._M = np.diag(np.concatenate([np.full(3, self.mass), self.inertia]))
        elif model not in ("paper", "mujoco-box", "mujoco-ellipsoid"):
            raise ValueError(f"unknown drag model {model!r}")

    def forces(
        self, R: np.ndarray, v: np.ndarray, w: np.ndarray, accel: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Drag force (B,3) and torque (B,3) or None (paper model), world frame, for this step.

        R: (B,3,3) body rotations; v, w: (B,3) COM linear and angular velocities, world frame;
        accel: (B,3) the known acceleration the engine will add this step (gravity + buoyancy).
        """
        dt, m = self.dt, self.mass
        if self.model.startswith("mujoco-"):  # the engine's own fluid model applies the drag
            return np.zeros_like(v), np.zeros_like(v)
        v_pre = v + dt * accel  # where the engine would end without drag
        v_b = np.einsum("bji,bj->bi", R, v)
        if self.model == "paper":
            c = 0.5 * self.cd * self.rho * (np.abs(v_b) @ self.areas)  # N s/m, = k(u) |v|
            # m (v' - v_pre) / dt with v' = v_pre m / (m + c dt).
            return -(c / (m + c * dt))[:, None] * m * v_pre, None
        w_b = np.einsum("bji,bj->bi", R, w)
        x = np.concatenate([v_b, w_b], axis=1)  # (B,6) twist, body axes
        # un of each + patch; its opposite - patch has -un, and whichever leads pushes along n.
        un = x @ self._g.T  # (B,Q)
        c = 0.5 * self.cd * self.rho * self._a_pair * np.abs(un)  # (B,Q) N s/m
        D = np.einsum("bq,qij->bij", c, self._gg)
        if self.cf:  # skin friction: damping c_f |u_t| on the tangential part, every patch
            u = np.einsum("pij,bj->bpi", self._G, x)  # (B,P,3)
            ut = u - np.einsum("bpi,pi->bp", u, self._n_all)[..., None] * self._n_all
            cf = 0.5 * self.cf * self.rho * self._a_all * np.linalg.norm(ut, axis=-1)
            D = D + np.einsum("bp,pij->bij", cf, self._Ht)
        x_h = np.concatenate([np.einsum("bji,bj->bi", R, v_pre), w_b], axis=1)
        Mx = x_h @ self._M  # M symmetric
        x_d = np.linalg.solve(self._M[None] + dt * D, Mx[..., None])[..., 0]
        impulse_b = (x_d - x_h) @ self._M  # body-frame impulse
        F = np.einsum("bij,bj->bi", R, impulse_b[:, :3]) / dt
        T = np.einsum("bij,bj->bi", R, impulse_b[:, 3:]) / dt
        return F, T


class ChainDrag:
    """The drag of a batch of chains of boxes that may differ in size: one `DragIntegrator` per
    distinct box (mass and inertia go with the size: one body density), each applied to its
    rows. Rows are every fish's B bodies, fish-major (N B of them). A chain of equal boxes (the
    built-in fish) has one, applied to all rows: the equal boxes' arithmetic, bit for bit.

    sizes (B, 3) m, masses (B,) kg, inertias (B, 3) kg m^2 (principal, body axes); the rest as
    `DragIntegrator`'s.
    """

    def __init__(self, sizes, masses, inertias, rho, cd, dt, model="pressure", k=2, cf=0.0):
        sizes = [tuple(float(x) for x in size) for size in np.asarray(sizes, dtype=float)]
        self.B = len(sizes)
        distinct = list(dict.fromkeys(sizes))
        self.shape_of = np.array([distinct.index(size) for size in sizes], dtype=np.int64)
        first = [sizes.index(size) for size in distinct]
        self.parts = [
            DragIntegrator(sizes[b], masses[b], inertias[b], rho, cd, dt, model, k, cf)
            for b in first
        ]
        lead = self.parts[0]
        self.rho, self.cd, self.cf, self.dt, self.model = (
            lead.rho,
            lead.cd,
            lead.cf,
            lead.dt,
            lead.model,
        )
        self._rows: dict[int, list[np.ndarray]] = {}

    def _groups(self, rows: int) -> list[np.ndarray]:
        """The row indices of each distinct box among `rows` fish-major rows."""
        if rows not in self._rows:
            shape = np.tile(self.shape_of, rows // self.B)
            self._rows[rows] = [np.flatnonzero(shape == s) for s in range(len(self.parts))]
        return self._rows[rows]

    def forces(self, R, v, w, accel):
        """`DragIntegrator.forces` over rows of fish-major bodies, each by its own box."""
        if len(self.parts) == 1:
            return self.parts[0].forces(R, v, w, accel)
        # Each box's law over all the rows, kept where it is theirs: every call then sees the
        # whole batch, as with equal boxes. A call on a subset would round a fish by the batch
        # it is in (numpy's matrix products take another path for a single row).
        F = np.empty_like(v)
        T = None if self.model == "paper" else np.empty_like(v)
        for part, idx in zip(self.parts, self._groups(len(v))):
            f, t = part.forces(R, v, w, accel)
            F[idx] = f[idx]
            if T is not None:
                T[idx] = t[idx]
        return F, T

    def stacked(self) -> tuple:
        """The pressure law's arrays of every distinct box, stacked (`kernels.pressure_drag`):
        g, a_pair, G, n_all, a_all, Ht and the mass matrix's diagonal, each with a leading axis
        over the distinct boxes."""
        parts = self.parts
        return tuple(
            np.ascontiguousarray(np.stack(arrays))
            for arrays in zip(
                *(
                    (p._g, p._a_pair, p._G, p._n_all, p._a_all, p._Ht, np.diag(p._M).copy())
                    for p in parts
                )
            )
        )
