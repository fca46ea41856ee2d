"""A whole episode of networks on the MuJoCo world in one compiled call, without the GIL: what
`evaluator.run_episode` does with a `Network` on that world, bit for bit, at the engine's speed.

Per control step, in the order of `run_episode` and `SwimTask.step`: the network's targets
from the joint state (`controller_node.kernels.network_targets`), clipped to the target limit,
the control step (`fluid_sim_node.kernels.control_step`: substeps engine steps and the
divergence hold), then x(t + 1) added to the fitness, NaN for a diverged fish. Python runs once
per episode (reset and read-out), never per step. Without the GIL, episodes of separate worlds
run on threads at once (`Evaluator(threads=...)`).

Only where the world's control step is compiled (`MujocoWorld.compiled`: the pressure law, with
or without skin friction); `run_compiled` returns None elsewhere and the caller steps in Python.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

import controller_node.kernels
import fluid_sim_node.kernels
from controller_node.kernels import NetworkKernel, network_targets
from fluid_sim_node.kernels import control_step
from fluidfish import native

# The episode inlines both packages' kernels: its cache goes when either file changes.
native.fresh_cache(__file__, controller_node.kernels.__file__, fluid_sim_node.kernels.__file__)

__all__ = ["run_compiled"]

#: What `network_episode` returns when the episode could not go on.
_NOT_FINITE, _UNSETTLED = -1, -2


@njit(cache=True, nogil=True)
def network_episode(
    steps, substeps, limit, step_args, hold_args, net_args, q, qd, targets, raw, pos, com0x,
    diverged, fitness, x,
):  # fmt: skip  # pragma: no cover - compiled
    """`steps` control steps of the networks `net_args` driving the world of `step_args`;
    fitness (N,) and x (N,) filled. Returns the steps taken, or _NOT_FINITE (a network gave a
    non-finite target), _UNSETTLED (a servo did not settle)."""
    N, n = q.shape
    B = pos.shape[0] // N
    for _t in range(steps):
        network_targets(q, qd, *net_args, raw)
        for k in range(N):
            for j in range(n):
                a = raw[k, j]
                if not np.isfinite(a):
                    return _NOT_FINITE
                targets[k, j] = min(max(a, -limit), limit)
        unsettled, _ = control_step(substeps, False, True, step_args, hold_args)
        if unsettled:
            return _UNSETTLED
        for k in range(N):
            s = 0.0
            for b in range(k * B, (k + 1) * B):
                s += pos[b, 0]
            x[k] = s / B - com0x[k]
            fitness[k] += x[k]
            if diverged[k]:
                fitness[k] = np.nan
    return steps


def run_compiled(world, network, steps: int):
    """(fitness, distance, diverged) of `steps` steps of `network` on `world` from its reset, in
    one compiled call; None if the world's control step is not compiled."""
    if not getattr(world, "compiled", False):
        return None
    world.reset()
    a = world.kernel_arrays()
    N = world.N
    fitness, x, raw = np.zeros(N), np.zeros(N), np.empty((N, world.n))
    done = network_episode(
        steps,
        world.config.substeps,
        math.radians(world.config.target_limit_deg),
        a["step_args"],
        a["hold_args"],
        NetworkKernel(network).args,
        a["q"],
        a["qd"],
        a["targets"],
        raw,
        a["pos"],
        a["com0x"],
        a["diverged"],
        fitness,
        x,
    )
    if done == _NOT_FINITE:
        raise ValueError("joint targets must be finite")
    if done == _UNSETTLED:
        raise RuntimeError(fluid_sim_node.kernels.UNSETTLED)
    world.steps_taken = steps
    diverged = world.diverged.copy()
    return fitness, np.where(diverged, np.nan, x), diverged
