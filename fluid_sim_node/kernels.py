"""Compiled per-body loops of the MuJoCo world's hot path (numba), each the same algebra as a
numpy statement of it, which stays the reference the tests check by hand:

- `pressure_drag`: `fluid.DragIntegrator.forces` for the pressure model (the default fluid;
  also with skin friction), checked against it to rounding
  (tests/test_engines.py::test_the_compiled_drag_is_the_numpy_law);
- `servo_problem`, `servo_torques`: the box-bounded velocity motor of `mujoco_world.MujocoWorld`
  (its docstring), solved fish by fish with its own active set;
- `read_state`: MuJoCo's body poses and spatial velocities (at each tree's centre of mass) as
  the world's arrays (each box's centre-of-mass velocity v_c + w x (p - c));
- `wrenches`, `centres_of_mass`, `fish_centres`, `com_law`: the applied wrenches and the
  centre-of-mass law of `world.BatchWorld._com_shift`, on the engine's qpos/qvel;

Why compiled: at 30 fish the numpy versions spend their time in per-call overhead (about a
microsecond per array operation, dozens of operations per engine step) rather than arithmetic;
a loop over bodies does the same arithmetic once per element. Compiled once per machine and
cached next to this file (numba's `cache=True`, about 4 s the first time); a process that
finds the cache loads it in a fraction of a second.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fluidfish import native
from fluidfish.native import call2, call_solve

native.fresh_cache(__file__)  # the kernels inline native's intrinsics

__all__ = [
    "pressure_drag",
    "servo_problem",
    "servo_torques",
    "read_state",
    "wrenches",
    "centres_of_mass",
    "fish_centres",
    "com_law",
]


@njit(cache=True, fastmath=False)
def pressure_drag(
    R, v, w, accel, shape_of, g, a_pair, G, n_all, a_all, Ht, M_diag, half_cd_rho, half_cf_rho,
    dt, F, T,
):  # fmt: skip  # pragma: no cover - compiled
    """Drag force F (B,3) and torque T (B,3), world frame, of `fluid.ChainDrag.forces` (the
    pressure model; body b is box shape_of[b % len(shape_of)] of the arrays stacked by
    `ChainDrag.stacked`): damping D = sum_q c_q g_q g_q^T with
    c_q = 1/2 C_D rho a_q |g_q . x|, plus, where half_cf_rho > 0, the skin friction's
    sum_p c_p Ht_p with c_p = 1/2 C_f rho a_p |u_t| (u_p = G_p x, u_t its part along the
    patch), then (M + dt D) x' = M x_h solved by Cholesky, impulse M (x' - x_h) / dt."""
    B = R.shape[0]
    Q = g.shape[1]
    P = a_all.shape[1] if half_cf_rho != 0.0 else 0
    S = shape_of.shape[0]
    x = np.empty(6)
    xh = np.empty(6)
    A = np.empty((6, 6))
    y = np.empty(6)
    u = np.empty(3)
    for b in range(B):
        sh = shape_of[b % S]
        gk, ak, Gk, nk = g[sh], a_pair[sh], G[sh], n_all[sh]
        aak, Htk, Mk = a_all[sh], Ht[sh], M_diag[sh]
        for i in range(3):
            s_v = 0.0
            s_w = 0.0
            s_h = 0.0
            for j in range(3):
                s_v += R[b, j, i] * v[b, j]
                s_w += R[b, j, i] * w[b, j]
                s_h += R[b, j, i] * (v[b, j] + dt * accel[b, j])
            x[i] = s_v
            x[3 + i] = s_w
            xh[i] = s_h
            xh[3 + i] = s_w
        for i in range(6):
            for j in range(6):
                A[i, j] = 0.0
            A[i, i] = Mk[i]
        for q in range(Q):
            un = 0.0
            for i in range(6):
                un += gk[q, i] * x[i]
            c = dt * half_cd_rho * ak[q] * abs(un)
            if c != 0.0:  # the lower triangle: all the Cholesky below reads
                for i in range(6):
                    ci = c * gk[q, i]
                    for j in range(i + 1):
                        A[i, j] += ci * gk[q, j]
        for p in range(P):
            un = 0.0
            for i in range(3):
                s = 0.0
                for j in range(6):
                    s += Gk[p, i, j] * x[j]
                u[i] = s
                un += s * nk[p, i]
            ut2 = 0.0
            for i in range(3):
                t = u[i] - un * nk[p, i]
                ut2 += t * t
            c = dt * half_cf_rho * aak[p] * np.sqrt(ut2)
            if c != 0.0:
                for i in range(6):
                    for j in range(i + 1):
                        A[i, j] += c * Htk[p, i, j]
        # Cholesky A = L L^T in place (lower triangle), then solve L L^T x' = M x_h.
        for j in range(6):
            s = A[j, j]
            for k in range(j):
                s -= A[j, k] * A[j, k]
            d = np.sqrt(s)
            A[j, j] = d
            for i in range(j + 1, 6):
                s = A[i, j]
                for k in range(j):
                    s -= A[i, k] * A[j, k]
                A[i, j] = s / d
        for i in range(6):
            s = Mk[i] * xh[i]
            for k in range(i):
                s -= A[i, k] * y[k]
            y[i] = s / A[i, i]
        for i in range(5, -1, -1):
            s = y[i]
            for k in range(i + 1, 6):
                s -= A[k, i] * y[k]
            y[i] = s / A[i, i]
        for i in range(3):
            f = 0.0
            t = 0.0
            for j in range(3):
                f += R[b, i, j] * Mk[j] * (y[j] - xh[j])
                t += R[b, i, j] * Mk[3 + j] * (y[3 + j] - xh[3 + j])
            F[b, i] = f / dt
            T[b, i] = t / dt


@njit(cache=True)
def _solve_set(A, b, pinned, value, n, x, M, r):  # pragma: no cover - compiled
    """x with A x = b on the free joints and x = value on the pinned ones (Gaussian elimination,
    no pivoting: the free block of an SPD matrix is SPD)."""
    for i in range(n):
        for j in range(n):
            M[i, j] = (1.0 if i == j else 0.0) if pinned[i] else A[i, j]
        r[i] = value[i] if pinned[i] else b[i]
    for k in range(n - 1):
        for i in range(k + 1, n):
            f = M[i, k] / M[k, k]
            if f != 0.0:
                for j in range(k, n):
                    M[i, j] -= f * M[k, j]
                r[i] -= f * r[k]
    for k in range(n - 1, -1, -1):
        s = r[k]
        for j in range(k + 1, n):
            s -= M[k, j] * x[j]
        x[k] = s / M[k, k]


@njit(cache=True)
def servo_torques(A, b, limit, pinned, sign, tau):  # pragma: no cover - compiled
    """Per fish k: torques tau[k, j] in [-limit[j], limit[j]] with A[k] tau = b[k] on the joints
    not at the limit, the pinned ones pushing the way their speed error asks. Active set per fish,
    started from `pinned`/`sign` (last engine step's, updated in place): pin every violation,
    free every pinned joint whose error turned back; after two rounds one violation a round
    (pinning all at once can cycle when joints are strongly coupled). Returns the number of
    fish that did not settle (0 always, in practice)."""
    N, n = b.shape
    M = np.empty((n, n))
    r = np.empty(n)
    x = np.empty(n)
    value = np.empty(n)
    unsettled = 0
    for k in range(N):
        settled = False
        for round_ in range(6 * n + 6):
            for j in range(n):
                value[j] = sign[k, j] * limit[j]
            _solve_set(A[k], b[k], pinned[k], value, n, x, M, r)
            worst = -1
            worst_size = 0.0
            changed = False
            for j in range(n):
                if not pinned[k, j] and abs(x[j]) > limit[j]:
                    changed = True
                    if abs(x[j]) > worst_size:
                        worst_size = abs(x[j])
                        worst = j
            back = np.zeros(n, dtype=np.bool_)
            for j in range(n):
                if pinned[k, j]:
                    res = b[k, j]
                    for i in range(n):
                        res -= A[k, j, i] * x[i]
                    if sign[k, j] * res < 0.0:
                        back[j] = True
                        changed = True
            if not changed:
                settled = True
                break
            for j in range(n):
                over = not pinned[k, j] and abs(x[j]) > limit[j]
                if over and (round_ < 2 or j == worst):
                    pinned[k, j] = True
                    sign[k, j] = 1.0 if x[j] > 0 else -1.0
                elif back[j]:
                    pinned[k, j] = False
                    sign[k, j] = 0.0
        if not settled:
            unsettled += 1
        for j in range(n):
            tau[k, j] = x[j] if np.isfinite(x[j]) else 0.0
    return unsettled


@njit(cache=True)
def servo_problem(
    targets, q, qvel, qacc_smooth, minv, gain, max_speed, dt, A, b
):  # pragma: no cover - compiled
    """The servo's box-bounded problem of each fish k from the engine's arrays: commanded speeds
    u = clip(gain (target - q), +-max_speed[j]) at joint j, the joint speeds without motors
    v_free = qd + dt qacc_smooth, A[k] = dt M^-1 on the joints (`minv` holds M^-1 e_j of every
    fish's joint j, stacked), b[k] = u - v_free."""
    N, n = targets.shape
    nv = 6 + n
    for k in range(N):
        for j in range(n):
            u = gain * (targets[k, j] - q[k, j])
            if u > max_speed[j]:
                u = max_speed[j]
            elif u < -max_speed[j]:
                u = -max_speed[j]
            b[k, j] = u - (qvel[k * nv + 6 + j] + dt * qacc_smooth[k * nv + 6 + j])
            for i in range(n):
                A[k, i, j] = dt * minv[j, k * nv + 6 + i]


@njit(cache=True)
def read_state(
    xipos, ximat, xquat, cvel, subtree_com, root, qpos, qvel, n, pos, R, quat, v, w, q, qd
):  # pragma: no cover - compiled
    """The world's state arrays from MuJoCo's (body 0, the world, left out): each box's centre of
    mass, rotation, quaternion (x, y, z, w), centre-of-mass velocity v_c + w x (p - c) and
    angular velocity; each fish's joint angles and speeds."""
    nb = pos.shape[0]
    for b in range(nb):
        for i in range(3):
            pos[b, i] = xipos[b + 1, i]
            for j in range(3):
                R[b, i, j] = ximat[b + 1, 3 * i + j]
        quat[b, 0] = xquat[b + 1, 1]
        quat[b, 1] = xquat[b + 1, 2]
        quat[b, 2] = xquat[b + 1, 3]
        quat[b, 3] = xquat[b + 1, 0]
        wx, wy, wz = cvel[b + 1, 0], cvel[b + 1, 1], cvel[b + 1, 2]
        c = root[b]
        rx = xipos[b + 1, 0] - subtree_com[c, 0]
        ry = xipos[b + 1, 1] - subtree_com[c, 1]
        rz = xipos[b + 1, 2] - subtree_com[c, 2]
        v[b, 0] = cvel[b + 1, 3] + (wy * rz - wz * ry)
        v[b, 1] = cvel[b + 1, 4] + (wz * rx - wx * rz)
        v[b, 2] = cvel[b + 1, 5] + (wx * ry - wy * rx)
        w[b, 0] = wx
        w[b, 1] = wy
        w[b, 2] = wz
    N = q.shape[0]
    for k in range(N):
        for j in range(n):
            q[k, j] = qpos[k * (7 + n) + 7 + j]
            qd[k, j] = qvel[k * (6 + n) + 6 + j]


@njit(cache=True)
def wrenches(F, T, buoyancy_z, xfrc, bodies_per_fish):  # pragma: no cover - compiled
    """MuJoCo's applied wrench of every body, (force + buoyancy, torque) at its centre of mass
    (buoyancy_z: each box's of a fish);
    a fish with any non-finite force gets none (it is diverging; see MujocoWorld._engine_step).
    Returns how many fish were left without."""
    nb = F.shape[0]
    bad = 0
    for f0 in range(0, nb, bodies_per_fish):
        finite = True
        for b in range(f0, f0 + bodies_per_fish):
            for i in range(3):
                if not (np.isfinite(F[b, i]) and np.isfinite(T[b, i])):
                    finite = False
        for b in range(f0, f0 + bodies_per_fish):
            for i in range(3):
                up = buoyancy_z[b - f0] if i == 2 else 0.0
                xfrc[b, i] = F[b, i] + up if finite else 0.0
                xfrc[b, 3 + i] = T[b, i] if finite else 0.0
        if not finite:
            bad += 1
    return bad


@njit(cache=True)
def centres_of_mass(pos, v, B, masses, fish_mass, uniform, com, vcom):  # pragma: no cover
    """Each fish's centre of mass and its velocity: equal boxes (uniform), the mean of its B
    boxes', summed in box order like numpy's mean; else weighted by the boxes' masses."""
    N = com.shape[0]
    for k in range(N):
        for i in range(3):
            s = 0.0
            t = 0.0
            for j in range(B):
                if uniform:
                    s += pos[k * B + j, i]
                    t += v[k * B + j, i]
                else:
                    s += masses[j] * pos[k * B + j, i]
                    t += masses[j] * v[k * B + j, i]
            if uniform:
                com[k, i] = s / B
                vcom[k, i] = t / B
            else:
                com[k, i] = s / fish_mass
                vcom[k, i] = t / fish_mass


@njit(cache=True)
def fish_centres(
    qpos, qvel, n, lengths, masses, fish_mass, uniform, com, vcom
):  # pragma: no cover - compiled
    """Each fish's centre of mass and its velocity straight from qpos/qvel, by the chain's
    kinematics (MuJoCo's own needs a whole `mj_step1`): a free base box (its frame at its centre
    of mass, spin in body axes), then n boxes of lengths `lengths[1:]` on hinges about the
    base's y axis, each hinge on the shared edge; box j+1 pitched by phi_j = q_0 + ... + q_j.
    Equal boxes (uniform): the mean of the boxes' centres; else weighted by `masses`."""
    N = com.shape[0]
    B = n + 1
    hx = np.empty(n)
    hz = np.empty(n)
    hy = np.empty(n)
    for k in range(N):
        o, u = k * (7 + n), k * (6 + n)
        px, py, pz = qpos[o], qpos[o + 1], qpos[o + 2]
        qw, qx, qy, qz = qpos[o + 3], qpos[o + 4], qpos[o + 5], qpos[o + 6]
        # R0 columns ex, ey, ez from the unit quaternion (w, x, y, z).
        exx, exy, exz = (
            1 - 2 * (qy * qy + qz * qz),
            2 * (qx * qy + qz * qw),
            2 * (qx * qz - qy * qw),
        )
        eyx, eyy, eyz = (
            2 * (qx * qy - qz * qw),
            1 - 2 * (qx * qx + qz * qz),
            2 * (qy * qz + qx * qw),
        )
        ezx, ezy, ezz = (
            2 * (qx * qz + qy * qw),
            2 * (qy * qz - qx * qw),
            1 - 2 * (qx * qx + qy * qy),
        )
        lx, ly, lz = qvel[u + 3], qvel[u + 4], qvel[u + 5]
        wx = exx * lx + eyx * ly + ezx * lz  # w0 = R0 w_local
        wy = exy * lx + eyy * ly + ezy * lz
        wz = exz * lx + eyz * ly + ezz * lz
        vx, vy, vz = qvel[u], qvel[u + 1], qvel[u + 2]
        m0 = 1.0 if uniform else masses[0]
        sx, sy, sz = m0 * px, m0 * py, m0 * pz
        tx, ty, tz = m0 * vx, m0 * vy, m0 * vz
        box = lengths[0]
        hingex, hingey, hingez = px - 0.5 * box * exx, py - 0.5 * box * exy, pz - 0.5 * box * exz
        phi = 0.0
        for j in range(n):
            phi += qpos[o + 7 + j]
            c, s_ = np.cos(phi), np.sin(phi)
            ax, ay, az = c * exx - s_ * ezx, c * exy - s_ * ezy, c * exz - s_ * ezz
            hx[j], hy[j], hz[j] = hingex, hingey, hingez
            box = lengths[j + 1]
            cx, cy, cz = hingex - 0.5 * box * ax, hingey - 0.5 * box * ay, hingez - 0.5 * box * az
            rx, ry, rz = cx - px, cy - py, cz - pz
            bx = vx + (wy * rz - wz * ry)
            by = vy + (wz * rx - wx * rz)
            bz = vz + (wx * ry - wy * rx)
            for i in range(j + 1):
                qd = qvel[u + 6 + i]
                dx, dy, dz = cx - hx[i], cy - hy[i], cz - hz[i]
                bx += qd * (eyy * dz - eyz * dy)
                by += qd * (eyz * dx - eyx * dz)
                bz += qd * (eyx * dy - eyy * dx)
            mj = 1.0 if uniform else masses[j + 1]
            sx += mj * cx
            sy += mj * cy
            sz += mj * cz
            tx += mj * bx
            ty += mj * by
            tz += mj * bz
            hingex, hingey, hingez = hingex - box * ax, hingey - box * ay, hingez - box * az
        total = B if uniform else fish_mass
        com[k, 0], com[k, 1], com[k, 2] = sx / total, sy / total, sz / total
        vcom[k, 0], vcom[k, 1], vcom[k, 2] = tx / total, ty / total, tz / total


@njit(cache=True)
def com_law(
    com0, vcom0, com, vcom, xfrc, gravity, dt, fish_mass, B, qpos, qvel, n
):  # pragma: no cover - compiled
    """`BatchWorld._com_shift` on the engine's state: each fish's centre of mass (now at com, vcom)
    put where Newton's law takes it from (com0, vcom0) over the step, v_c' = v_c + dt (g + sum F
    / M), c' = c + dt v_c', by shifting its base's position and linear velocity. xfrc holds the
    external forces applied (0 for a fish left without)."""
    N = com.shape[0]
    for k in range(N):
        for i in range(3):
            f = 0.0
            for j in range(B):
                f += xfrc[k * B + j, i]
            accel = f / fish_mass - (gravity if i == 2 else 0.0)
            v_target = vcom0[k, i] + dt * accel
            qpos[k * (7 + n) + i] += com0[k, i] + dt * v_target - com[k, i]
            qvel[k * (6 + n) + i] += v_target - vcom[k, i]


# --------------------------------------------------------------------------- the whole step
# `engine_step` and `control_step` are `MujocoWorld._engine_step` and `BatchWorld.step` (with
# its divergence check) with MuJoCo's own functions called by address (fluidfish.native), so
# that a control step is one call with no Python and the GIL released: the kernels above in the
# same order, the same arithmetic, hence the same result bit for bit (tests/test_engines.py).
# Their arguments are the world's arrays, gathered once by `MujocoWorld._kernel_args`.

# Indices of the float settings `s` and of MuJoCo's functions `fns` (native.MUJOCO_FUNCTIONS).
S_GAIN, S_DT, S_GRAVITY, S_FISH_MASS, S_RUNAWAY, S_HALF_CD_RHO, S_HALF_CF_RHO = range(7)
#: The length of `s`.
S_COUNT = 7
F_STEP1, F_STEP2, F_FWD_ACCELERATION, F_SOLVE_M, F_STEP = range(5)

#: What a servo that did not settle raises (`servo_torques` returns how many).
UNSETTLED = "servo: the torque-limited joint speeds did not settle (report this)"


@njit(cache=True, nogil=True)
def engine_step(
    passive, fluid, m, d, fns, s, n, com_correction, uniform, lengths, masses, buoyancy_z,
    torque_limits, joint_speeds,
    R, v, w, accel, shape_of, g, a_pair, G, n_all, a_all, Ht, M_diag, F, T, xfrc, qfrc_joints,
    targets, q, qpos, qvel, qacc_smooth, minv, units, pinned, sign, A, b, tau,
    com0, vcom0, com_new, vcom_new,
    xipos, ximat, xquat, cvel, subtree_com, root, pos, quat, qd,
):  # fmt: skip  # pragma: no cover - compiled
    """One engine step of every fish (MujocoWorld._engine_step); returns the number of fish whose
    servo did not settle."""
    B = n + 1
    dt = s[S_DT]
    nb = F.shape[0]
    if fluid:
        pressure_drag(
            R, v, w, accel, shape_of, g, a_pair, G, n_all, a_all, Ht, M_diag,
            s[S_HALF_CD_RHO], s[S_HALF_CF_RHO], dt, F, T,
        )  # fmt: skip
        wrenches(F, T, buoyancy_z, xfrc, B)
    else:
        for i in range(nb):
            for j in range(3):
                F[i, j] = 0.0
                T[i, j] = 0.0
            for j in range(6):
                xfrc[i, j] = 0.0
    N = qfrc_joints.shape[0]
    for k in range(N):
        for j in range(n):
            qfrc_joints[k, j] = 0.0
    unsettled = 0
    if not passive and torque_limits.max() > 0:
        call2(fns[F_FWD_ACCELERATION], m, d)
        call_solve(fns[F_SOLVE_M], m, d, minv.ctypes.data, units.ctypes.data, units.shape[0])
        servo_problem(targets, q, qvel, qacc_smooth, minv, s[S_GAIN], joint_speeds, dt, A, b)
        unsettled = servo_torques(A, b, torque_limits, pinned, sign, tau)
        for k in range(N):
            for j in range(n):
                qfrc_joints[k, j] = tau[k, j]
    if com_correction:
        centres_of_mass(pos, v, B, masses, s[S_FISH_MASS], uniform, com0, vcom0)
    call2(fns[F_STEP2], m, d)
    if com_correction:
        fish_centres(qpos, qvel, n, lengths, masses, s[S_FISH_MASS], uniform, com_new, vcom_new)
        com_law(
            com0, vcom0, com_new, vcom_new, xfrc, s[S_GRAVITY], dt, s[S_FISH_MASS], B,
            qpos, qvel, n,
        )  # fmt: skip
    call2(fns[F_STEP1], m, d)
    read_state(
        xipos, ximat, xquat, cvel, subtree_com, root, qpos, qvel, n, pos, R, quat, v, w, q, qd
    )
    return unsettled


@njit(cache=True, nogil=True)
def hold_diverged(
    m, d, fns, s, diverged, qpos, qvel, start_qpos, pinned, sign,
    pos, quat, v, w, q, qd, R, rest_pos, rest_quat, rest_v, rest_w, rest_q, rest_qd, rest_R,
):  # fmt: skip  # pragma: no cover - compiled
    """`BatchWorld._check_divergence` of the MuJoCo world: flag every fish whose state is not
    finite or one of whose boxes is faster than the runaway speed (|v| summed as numpy's norm
    sums), and hold every flagged fish at the start pose, at rest (its engine state and the
    world's rows; the other fish's rows are not re-read). Returns how many fish are held."""
    N, n = q.shape
    B = n + 1
    runaway = s[S_RUNAWAY]
    held = 0
    for k in range(N):
        if not diverged[k]:
            finite = True
            fast = False
            for b in range(k * B, (k + 1) * B):
                for i in range(3):
                    if not (np.isfinite(pos[b, i]) and np.isfinite(v[b, i])):
                        finite = False
                    if not np.isfinite(w[b, i]):
                        finite = False
                speed = np.sqrt(v[b, 0] * v[b, 0] + v[b, 1] * v[b, 1] + v[b, 2] * v[b, 2])
                if not speed <= runaway:
                    fast = True
            for j in range(n):
                if not (np.isfinite(q[k, j]) and np.isfinite(qd[k, j])):
                    finite = False
            diverged[k] = (not finite) or fast
        if diverged[k]:
            held += 1
    if held == 0:
        return 0
    nq, nv = qpos.shape[0] // N, qvel.shape[0] // N
    for k in range(N):
        if diverged[k]:
            for i in range(nq):
                qpos[k * nq + i] = start_qpos[i]
            for i in range(nv):
                qvel[k * nv + i] = 0.0
            for j in range(n):
                pinned[k, j] = False
                sign[k, j] = 0.0
    call2(fns[F_STEP1], m, d)
    for k in range(N):
        if diverged[k]:
            for bb in range(B):
                b = k * B + bb
                for i in range(3):
                    pos[b, i] = rest_pos[bb, i]
                    v[b, i] = rest_v[bb, i]
                    w[b, i] = rest_w[bb, i]
                    for j in range(3):
                        R[b, i, j] = rest_R[bb, i, j]
                for i in range(4):
                    quat[b, i] = rest_quat[bb, i]
            for j in range(n):
                q[k, j] = rest_q[j]
                qd[k, j] = rest_qd[j]
    return held


@njit(cache=True, nogil=True)
def control_step(substeps, passive, fluid, step_args, hold_args):  # pragma: no cover - compiled
    """`BatchWorld.step` after the targets are set: `substeps` engine steps, then the divergence
    check. Returns (fish whose servo did not settle, fish held)."""
    unsettled = 0
    for _ in range(substeps):
        unsettled += engine_step(passive, fluid, *step_args)
    return unsettled, hold_diverged(*hold_args)
