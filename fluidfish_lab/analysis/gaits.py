"""The hand-designed baseline: a sweep of open-loop sine gaits, every one a fish of one batch.

SWEEP        (frequency Hz, head-to-tail phase lag deg) of each gait, amplitude 30 deg
best_sine_gaits(sim, steps) -> distance (m) of every gait of SWEEP under sim's fish and fluid
WIDE_SWEEP   (frequency, phase lag, amplitude) over what the fish can do at all: frequencies to
             the 60 Hz controller's Nyquist rate (30 Hz), waves either way along the body,
             amplitudes to the joints' target limit (30 deg); the sweep of the controls
             (RULES.md section 6), whose optimum lies inside it by construction
"""

from __future__ import annotations

import numpy as np

__all__ = ["SWEEP", "WIDE_SWEEP", "best_sine_gaits", "wide_sine_gaits"]


SWEEP = [(f, p) for f in (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0) for p in (0, 45, 90, 135, 180)]
WIDE_FREQUENCIES = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 7.5, 10.0, 12.0, 15.0, 20.0, 30.0)
WIDE_SWEEP = [
    (f, p, a)
    for f in WIDE_FREQUENCIES
    for p in (-135, -90, -45, 0, 45, 90, 135, 180)
    for a in (10.0, 20.0, 30.0)
]


def _sweep_gaits(joints: int, dt: float, sweep=None):
    """A controller playing every sine gait of `sweep` (SWEEP's at 30 deg), one per fish."""
    from controller_node import Gait

    sweep = [(f, p, 30.0) for f, p in SWEEP] if sweep is None else sweep
    gaits = [Gait("sine", f, p, a, joints, dt) for f, p, a in sweep]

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


def wide_sine_gaits(sim, steps: int = 300) -> np.ndarray:
    """Distance (m) of every gait of WIDE_SWEEP under `sim`'s fish and fluid."""
    from evolution_node.evaluator import run_episode
    from fluid_sim_node import open_world

    with open_world(sim.with_(batch_size=len(WIDE_SWEEP))) as w:
        return run_episode(w, _sweep_gaits(sim.joints, sim.time_step, WIDE_SWEEP), steps).distance
