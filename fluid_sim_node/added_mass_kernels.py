"""Compiled loops of the MuJoCo world's added-mass step (numba), as `kernels` holds those of the
default control step: `added_mass_prepare` and `added_mass_finish`, the step of
`mujoco_world.MujocoWorld._added_mass_step` (its docstring), whose references are the mechanics
by hand and MuJoCo's own Jacobians (tests/test_added_mass.py); written first in numpy, which it
matched to 1e-12 over 120 steps of 3 bending fish, at a quarter of the time. Compiled once per
machine and cached next to this file, as `kernels`."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["added_mass_prepare", "added_mass_finish"]


@njit(cache=True)
def _cross_into(a0, a1, a2, b0, b1, b2, out, i0, i1, i2):  # pragma: no cover - compiled
    out[i0] = a1 * b2 - a2 * b1
    out[i1] = a2 * b0 - a0 * b2
    out[i2] = a0 * b1 - a1 * b0


@njit(cache=True)
def _rotated(phi, R, out):  # pragma: no cover - compiled
    """out = exp([phi]x) R (Rodrigues), 3 x 3."""
    angle = np.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    if angle < 1e-8:
        a, b = 1.0, 0.5
    else:
        a, b = np.sin(angle) / angle, (1.0 - np.cos(angle)) / (angle * angle)
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2], K[1, 2] = -phi[2], phi[1], -phi[0]
    K[1, 0], K[2, 0], K[2, 1] = phi[2], -phi[1], phi[0]
    E = np.eye(3) + a * K + b * (K @ K)
    for i in range(3):
        for j in range(3):
            s = 0.0
            for m in range(3):
                s += E[i, m] * R[m, j]
            out[i, j] = s


@njit(cache=True)
def _framed(R, diag, out):  # pragma: no cover - compiled
    """out = R diag(diag) R^T."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for m in range(3):
                s += R[i, m] * diag[m] * R[j, m]
            out[i, j] = s


@njit(cache=True)
def added_mass_prepare(
    n, dt, R, v, w, xipos, xpos, xanchor, xaxis, qvel, qfrc_smooth, columns, at, ar,
    Jp, Jr, Jp_last, Jr_last, fresh, P, H, Mt1, Mr1, Fk, Bp, Br, qacc_free, Xj,
):  # fmt: skip  # pragma: no cover - compiled
    """The added-mass step of every fish before its servo (`MujocoWorld._added_mass_step`):
    each box's Jacobians (Jp, Jr), its frame turned by its spin (Mt1, Mr1 = R' M R'^T), the
    fluid's known force (Fk), the step's Jdot qd dt (Bp, Br); the fish's mass matrix with the
    fluid's, factorised (Cholesky), and with it the free accelerations (qacc_free) and the
    response to a unit torque on each joint (Xj: (M + M_a)^-1 e_j)."""
    N = qacc_free.shape[0]
    B = n + 1
    nv = 6 + n
    Rt = np.zeros((3, 3))
    Mt = np.zeros((3, 3))
    f = np.zeros(nv)
    M = np.zeros((nv, nv))
    L = np.zeros((nv, nv))
    y = np.zeros(nv)
    rhs = np.zeros(nv)
    for k in range(N):
        base = k * B
        R0 = R[base]
        ox, oy, oz = xpos[1 + base, 0], xpos[1 + base, 1], xpos[1 + base, 2]
        for i in range(nv):
            f[i] = qfrc_smooth[k * nv + i]
            for j in range(nv):
                M[i, j] = columns[j, k * nv + i]  # the engine's M e_j, fish by fish
        for b in range(B):
            i_b = base + b
            x0, x1, x2 = xipos[1 + i_b, 0], xipos[1 + i_b, 1], xipos[1 + i_b, 2]
            r0, r1, r2 = x0 - ox, x1 - oy, x2 - oz
            for i in range(3):
                for c in range(nv):
                    Jp[k, b, i, c] = 0.0
                    Jr[k, b, i, c] = 0.0
                Jp[k, b, i, i] = 1.0
            col = np.zeros(3)
            for c in range(3):  # the base's spin, R0 w_local: -r x R0[:, c]
                _cross_into(R0[0, c], R0[1, c], R0[2, c], r0, r1, r2, col, 0, 1, 2)
                for i in range(3):
                    Jp[k, b, i, 3 + c] = col[i]
                    Jr[k, b, i, 3 + c] = R0[i, c]
            for j in range(b):  # hinge j turns the boxes after it
                jt = base + 1 + j
                a0, a1, a2 = xaxis[jt, 0], xaxis[jt, 1], xaxis[jt, 2]
                _cross_into(
                    a0, a1, a2, x0 - xanchor[jt, 0], x1 - xanchor[jt, 1], x2 - xanchor[jt, 2],
                    col, 0, 1, 2,
                )  # fmt: skip
                for i in range(3):
                    Jp[k, b, i, 6 + j] = col[i]
                Jr[k, b, 0, 6 + j], Jr[k, b, 1, 6 + j], Jr[k, b, 2, 6 + j] = a0, a1, a2
            for i in range(3):  # dt Jdot qd, from the last step's Jacobian
                sp, sr = 0.0, 0.0
                if not fresh[k]:
                    for c in range(nv):
                        sp += (Jp[k, b, i, c] - Jp_last[k, b, i, c]) * qvel[k * nv + c]
                        sr += (Jr[k, b, i, c] - Jr_last[k, b, i, c]) * qvel[k * nv + c]
                Bp[k, b, i], Br[k, b, i] = sp, sr
            _rotated(w[i_b] * dt, R[i_b], Rt)
            _framed(Rt, at, Mt1[k, b])
            _framed(Rt, ar, Mr1[k, b])
            if fresh[k]:  # the impulses from the state (else: those the last step ended with)
                _framed(R[i_b], at, Mt)
                for i in range(3):
                    P[k, b, i] = Mt[i, 0] * v[i_b, 0] + Mt[i, 1] * v[i_b, 1] + Mt[i, 2] * v[i_b, 2]
                _framed(R[i_b], ar, Mt)
                for i in range(3):
                    H[k, b, i] = Mt[i, 0] * w[i_b, 0] + Mt[i, 1] * w[i_b, 1] + Mt[i, 2] * w[i_b, 2]
            T = np.zeros(3)
            _cross_into(
                v[i_b, 0], v[i_b, 1], v[i_b, 2], P[k, b, 0], P[k, b, 1], P[k, b, 2], T, 0, 1, 2
            )  # fmt: skip
            for i in range(3):
                ap, ah = 0.0, 0.0
                for m in range(3):
                    ap += Mt1[k, b, i, m] * (v[i_b, m] + Bp[k, b, m])
                    ah += Mr1[k, b, i, m] * (w[i_b, m] + Br[k, b, m])
                Fk[k, b, i] = (P[k, b, i] - ap) / dt
                T[i] = (H[k, b, i] - ah) / dt - T[i]
            for c in range(nv):
                s = 0.0
                for i in range(3):
                    s += Jp[k, b, i, c] * Fk[k, b, i] + Jr[k, b, i, c] * T[i]
                f[c] += s
            for a in range(nv):  # + Jp^T Mt1 Jp + Jr^T Mr1 Jr
                for i in range(3):
                    tp, tr = 0.0, 0.0
                    for m in range(3):
                        tp += Jp[k, b, m, a] * Mt1[k, b, m, i]
                        tr += Jr[k, b, m, a] * Mr1[k, b, m, i]
                    if tp != 0.0 or tr != 0.0:
                        for c in range(nv):
                            M[a, c] += tp * Jp[k, b, i, c] + tr * Jr[k, b, i, c]
            for i in range(3):
                for c in range(nv):
                    Jp_last[k, b, i, c] = Jp[k, b, i, c]
                    Jr_last[k, b, i, c] = Jr[k, b, i, c]
        fresh[k] = False
        for i in range(nv):  # Cholesky: M = L L^T
            for j in range(i + 1):
                s = M[i, j]
                for m in range(j):
                    s -= L[i, m] * L[j, m]
                if i == j:
                    L[i, i] = np.sqrt(s)
                else:
                    L[i, j] = s / L[j, j]
        for col in range(1 + n):
            for i in range(nv):
                rhs[i] = f[i] if col == 0 else (1.0 if i == 5 + col else 0.0)
            for i in range(nv):
                s = rhs[i]
                for m in range(i):
                    s -= L[i, m] * y[m]
                y[i] = s / L[i, i]
            for i in range(nv - 1, -1, -1):
                s = y[i]
                for m in range(i + 1, nv):
                    s -= L[m, i] * rhs[m]
                rhs[i] = s / L[i, i]
            for i in range(nv):
                if col == 0:
                    qacc_free[k, i] = rhs[i]
                else:
                    Xj[k, i, col - 1] = rhs[i]


@njit(cache=True)
def added_mass_finish(
    n, dt, qacc_free, Xj, tau, Jp, Jr, Mt1, Mr1, Fk, Bp, Br, v, w, P, H, qacc, reaction
):  # pragma: no cover - compiled
    """The added-mass step after the servo: the accelerations with the servo's torques (qacc,
    the model's layout), the impulses the step ends with (P, H), the fluid's force on each box
    over the step (reaction: Fk - R' M_t R'^T Jp qdd, world frame)."""
    N = qacc_free.shape[0]
    B = n + 1
    nv = 6 + n
    acc = np.zeros(nv)
    for k in range(N):
        for i in range(nv):
            s = qacc_free[k, i]
            for j in range(n):
                s += Xj[k, i, j] * tau[k, j]
            acc[i] = s
            qacc[k * nv + i] = s
        for b in range(B):
            i_b = k * B + b
            lin = np.zeros(3)
            ang = np.zeros(3)
            for i in range(3):
                for c in range(nv):
                    lin[i] += Jp[k, b, i, c] * acc[c]
                    ang[i] += Jr[k, b, i, c] * acc[c]
            for i in range(3):
                sp, sh, sa = 0.0, 0.0, 0.0
                for m in range(3):
                    sp += Mt1[k, b, i, m] * (v[i_b, m] + Bp[k, b, m] + dt * lin[m])
                    sh += Mr1[k, b, i, m] * (w[i_b, m] + Br[k, b, m] + dt * ang[m])
                    sa += Mt1[k, b, i, m] * lin[m]
                P[k, b, i], H[k, b, i] = sp, sh
                reaction[i_b, i] = Fk[k, b, i] - sa
