"""Open-loop gaits: joint targets as a function of time only, for references and baselines.

A gait is a controller like `Network` (`targets(theta, omega) -> (N, n)` rad), except that it
ignores the state and reads its own clock: the k-th call since `reset()` is for the state at
t = k * dt (the paper's control grid), and its targets are what the servo tracks over the step
from t to t + dt.

==========================  ===================================================================
spec                        targets
==========================  ===================================================================
``sine:F:PHASE[:AMP]``      joint j (0 = nearest the head): AMP sin(2 pi F t - j PHASE); F in Hz,
                            PHASE and AMP in degrees (AMP default 30). PHASE > 0 is a wave that
                            travels from head to tail.
``stroke:F:RATIO[:AMP]``    the last joint only, the others held at 0. In each half period it
                            bends linearly from 0 to +-AMP in the fraction RATIO / (1 + RATIO) of
                            the half period and unbends linearly in the rest: up (+) in the first
                            half, down in the second. RATIO > 1 is eq. 9's slow bend, fast unbend.
==========================  ===================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Gait", "GaitError", "parse_gait"]


class GaitError(ValueError):
    """A gait spec that cannot be used; the message names the part that is wrong."""


@dataclass
class Gait:
    """An open-loop gait (see the module docstring) for `batch` fish of `joints` joints."""

    kind: str  # "sine" or "stroke"
    freq_hz: float
    shape: float  # sine: phase lag per joint, deg; stroke: bend / unbend duration ratio
    amp_deg: float
    joints: int
    dt: float
    batch: int = 1
    limit_deg: float = 30.0  # the target limit: actions are the angles over it
    _k: int = field(default=0, init=False, repr=False)  # calls since reset()

    @property
    def spec(self) -> str:
        """The spec string that parses back into this gait."""
        return f"{self.kind}:{self.freq_hz:g}:{self.shape:g}:{self.amp_deg:g}"

    def reset(self) -> None:
        """Back to t = 0."""
        self._k = 0

    def angles(self, t) -> np.ndarray:
        """Targets (..., joints) in rad at times t (s): the target limit (rad) times `actions(t)`,
        so that a gait given as actions to the Gymnasium environment (which multiplies them by
        the same limit) drives the fish exactly as here. At the default amplitude (the limit)
        the actions' amplitude is 1.0 and the angles are AMP x the profile, as they always were."""
        return math.radians(self.limit_deg) * self.actions(t)

    def actions(self, t) -> np.ndarray:
        """The targets at times t (s) as fractions of the target limit (..., joints): what the
        Gymnasium environment takes as its action (1 = the limit; above 1 is clipped there,
        as the servo clips the angle)."""
        t = np.asarray(t, dtype=float)[..., None]
        amp = self.amp_deg / self.limit_deg
        j = np.arange(self.joints)
        if self.kind == "sine":
            return amp * np.sin(2 * math.pi * self.freq_hz * t - j * math.radians(self.shape))
        half = 0.5 / self.freq_hz
        u = np.mod(t, 2 * half) / half  # [0, 2): first half up, second down
        sign = np.where(u < 1.0, 1.0, -1.0)
        u = np.mod(u, 1.0)
        bend = self.shape / (1.0 + self.shape)  # fraction of the half period spent bending
        profile = np.where(u < bend, u / bend, (1.0 - u) / (1.0 - bend))
        out = np.zeros(t.shape[:-1] + (self.joints,))
        out[..., -1] = (sign * amp * profile)[..., 0]
        return out

    def targets(self, theta=None, omega=None) -> np.ndarray:
        """Targets (batch, joints) in rad for the state at t = k dt of the k-th call; advances
        k."""
        t = self._k * self.dt
        self._k += 1
        return np.broadcast_to(self.angles(t), (self.batch, self.joints)).copy()


def parse_gait(spec: str, joints: int, dt: float, batch: int = 1, limit_deg: float = 30.0) -> Gait:
    """`sine:FREQ:PHASE_DEG[:AMP_DEG]` or `stroke:FREQ:RATIO[:AMP_DEG]` into a Gait (for a fish
    whose target limit is `limit_deg`)."""
    parts = spec.split(":")
    kind = parts[0]
    if kind not in ("sine", "stroke") or len(parts) not in (3, 4):
        raise GaitError(
            f"gait {spec!r}: expected sine:FREQ:PHASE_DEG[:AMP_DEG] or stroke:FREQ:RATIO[:AMP_DEG]"
        )
    try:
        values = [float(p) for p in parts[1:]]
    except ValueError:
        raise GaitError(
            f"gait {spec!r}: FREQ, {'PHASE_DEG' if kind == 'sine' else 'RATIO'} and AMP_DEG "
            "must be numbers"
        ) from None
    freq, shape = values[0], values[1]
    amp = values[2] if len(values) == 3 else 30.0
    if not all(math.isfinite(v) for v in values):
        raise GaitError(f"gait {spec!r}: values must be finite")
    if freq <= 0:
        raise GaitError(f"gait {spec!r}: FREQ must be > 0 Hz, got {freq:g}")
    if kind == "stroke" and shape <= 0:
        raise GaitError(
            f"gait {spec!r}: RATIO (bend time / unbend time) must be > 0, got {shape:g}"
        )
    if not 0 <= amp <= 90:
        raise GaitError(f"gait {spec!r}: AMP_DEG must be in [0, 90], got {amp:g}")
    return Gait(kind, freq, shape, amp, joints, dt, batch, limit_deg)
