"""The network in compiled code, bit for bit `network.Network.targets`, for kernels that run a
whole episode without Python (the MuJoCo world's, `evolution_node/episode.py`).

Bit for bit because it does numpy's arithmetic in numpy's order: every weighted sum is
accumulated input by input (as `Network.targets` does with elementwise operations), and tanh is
numpy's own float64 loop, called by its address (`fluidfish.native.ufunc_loop`), not the C
library's tanh, which differs from numpy's in the last bit for about a quarter of inputs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fluidfish import native
from fluidfish.native import call4, ufunc_loop

from .network import Network

native.fresh_cache(__file__)  # the kernels inline native's intrinsics

__all__ = ["NetworkKernel", "network_targets"]


@njit(cache=True, nogil=True)
def _tanh_pairs(fn, data, u, meta):  # pragma: no cover - compiled
    """u (m, 2) <- tanh(u) by numpy's loop, in place."""
    meta[0] = u.ctypes.data
    meta[1] = u.ctypes.data
    meta[2] = u.size
    meta[3] = 8
    meta[4] = 8
    call4(fn, meta.ctypes.data, meta.ctypes.data + 16, meta.ctypes.data + 24, data)


@njit(cache=True, nogil=True)
def _arguments(x, alpha, beta, u, row):  # pragma: no cover - compiled
    """u[row] <- the two tanh arguments of the transfer function f(x) (network.transfer)."""
    z = x / alpha
    u[row, 0] = 0.5 * (z + beta)
    u[row, 1] = 0.5 * (z - beta)


@njit(cache=True, nogil=True)
def network_targets(
    theta, omega, W1, W2, alpha, beta, scale, fn, data, uh, uo, meta, h, out
):  # pragma: no cover - compiled
    """Joint targets out (P, n), rad, of `Network.targets(theta, omega)`; uh (P*H, 2), uo
    (P*n, 2), meta (5,) int64 and h (P, H) are scratch."""
    P, n = theta.shape
    H = W1.shape[1]
    inputs = 2 * n + 1
    for p in range(P):
        for j in range(H):
            s = W1[p, j, 0] * theta[p, 0]
            for i in range(1, inputs):
                x = theta[p, i] if i < n else (omega[p, i - n] if i < 2 * n else 1.0)
                s = s + W1[p, j, i] * x
            _arguments(s, alpha[p], beta[p], uh, p * H + j)
    _tanh_pairs(fn, data, uh, meta)
    for p in range(P):
        for j in range(H):
            h[p, j] = 0.5 * (uh[p * H + j, 0] + uh[p * H + j, 1])
        for k in range(n):
            s = W2[p, k, 0] * h[p, 0]
            for j in range(1, H):
                s = s + W2[p, k, j] * h[p, j]
            _arguments(s, alpha[p], beta[p], uo, p * n + k)
    _tanh_pairs(fn, data, uo, meta)
    for p in range(P):
        for k in range(n):
            out[p, k] = scale * (0.5 * (uo[p * n + k, 0] + uo[p * n + k, 1]))


class NetworkKernel:
    """A `Network`'s weights and scratch arrays as `network_targets` takes them (`args`, after
    theta and omega)."""

    def __init__(self, network: Network) -> None:
        W1, W2 = network.W1, network.W2
        P, H, n = network.count, network.layout.hidden, network.layout.joints
        fn, data = ufunc_loop(np.tanh, "d")
        self.args = (
            np.ascontiguousarray(W1),
            np.ascontiguousarray(W2),
            np.ascontiguousarray(network.alpha[:, 0]),
            np.ascontiguousarray(network.beta[:, 0]),
            float(network.scale),
            fn,
            data,
            np.empty((P * H, 2)),
            np.empty((P * n, 2)),
            np.zeros(5, dtype=np.int64),
            np.empty((P, H)),
        )
        self.count, self.joints = P, n
        # The inputs are copied into arrays of the kernel's one compiled signature (writable,
        # aligned, C order): a view into a message's bytes (read-only, maybe unaligned) would
        # make numba compile another variant at the first step.
        self._theta, self._omega = np.empty((P, n)), np.empty((P, n))

    def targets(self, theta, omega) -> np.ndarray:
        """`Network.targets(theta, omega)`, compiled; theta and omega (P, n) or (P * n,)."""
        self._theta[...] = np.reshape(theta, (self.count, self.joints))
        self._omega[...] = np.reshape(omega, (self.count, self.joints))
        out = np.empty((self.count, self.joints))
        network_targets(self._theta, self._omega, *self.args, out)
        return out
