"""The hand-designed baseline: a sweep of open-loop sine gaits, every one a fish of one batch.

SWEEP        (frequency Hz, head-to-tail phase lag deg) of each gait, amplitude 30 deg
best_sine_gaits(sim, steps) -> distance (m) of every gait of SWEEP under sim's fish and fluid
"""

from __future__ import annotations

import numpy as np

__all__ = ["SWEEP", "best_sine_gaits"]


SWEEP = [(f, p) for f in (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0) for p in (0, 45, 90, 135, 180)]


def _sweep_gaits(joints: int, dt: float):
    """A controller playing every sine gait of SWEEP, one per fish."""
    from controller_node import Gait

    gaits = [Gait("sine", f, p, 30.0, joints, dt) for f, p in SWEEP]

    class Sweep:
        def reset(self):
            for g in gaits:
                g.reset()

        def targets(self, theta, omega):
            return np.concatenate([g.targets() for g in gaits])

    return Sweep()


def best_sine_gaits(sim, steps: int = 300) -> np.ndarray:
    """Distance (m) of every gait of SWEEP under `sim`'s fish and fluid (one batched episode)."""
    from evolution_node.evaluator import run_episode
    from fluid_sim_node import open_world

    with open_world(sim.with_(batch_size=len(SWEEP))) as w:
        return run_episode(w, _sweep_gaits(sim.joints, sim.time_step), steps).distance
