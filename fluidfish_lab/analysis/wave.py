"""The gait's measures as docs/replication/RULES.md section 4 defines them (pure numpy).

Every measure reads the episode's last 4 s (the first second is the start-up). Joints are
numbered from the head: column 0 of theta is joint 1, the front joint; the last is the tail.

- dominant frequency: the peak of the Hann-windowed periodogram of the angle, mean removed
  (zero-padded, so between the 0.25 Hz bins of 4 s), 0 for a joint whose range is under 1 deg;
- amplitude: half the range between the angle's 5th and 95th percentiles, degrees;
- periodicity: the angle's normalised autocorrelation at the lag nearest one dominant period;
- phase lag of joint i+1 behind joint i: minus the argument of the cross-spectrum
  conj(X_i(f0)) X_{i+1}(f0) at the front joint's dominant frequency f0 (Hann window), degrees in
  (-180, 180]; positive when the rear joint lags the one in front (a wave from head to tail).
  Unlike a lag in seconds from a cross-correlation, it is not ambiguous by half a period.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "WINDOW_S",
    "gait_measures",
    "dominant_frequency",
    "phase_lags",
    "periodicity",
    "swimming_numbers",
    "STROUHAL_RANGE",
]

#: Where efficient swimmers and flyers cruise: Taylor, Nudds & Thomas, Nature 425:707 (2003).
STROUHAL_RANGE = (0.2, 0.4)

#: s: the part of an episode the measures read (its end).
WINDOW_S = 4.0
#: deg: a joint whose angle ranges less than this does not oscillate (frequency 0).
STILL_DEG = 1.0
_PAD = 16  # zero-padding factor of the periodogram


def _window(theta: np.ndarray, dt: float) -> np.ndarray:
    th = np.asarray(theta, dtype=float)
    if th.ndim == 1:
        th = th[:, None]
    k = max(4, int(round(WINDOW_S / dt)))
    return th[-k:]


def dominant_frequency(x: np.ndarray, dt: float) -> float:
    """Hz, of one joint's angle over the window (see the module docstring)."""
    x = np.asarray(x, dtype=float)
    if np.degrees(x.max() - x.min()) < STILL_DEG:
        return 0.0
    n = x.size
    spec = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(n), n=_PAD * n))
    k = 1 + int(np.argmax(spec[1:]))
    return k / (_PAD * n * dt)


def _dft(x: np.ndarray, f: float, dt: float) -> complex:
    n = x.size
    t = np.arange(n) * dt
    return complex(np.sum((x - x.mean()) * np.hanning(n) * np.exp(-2j * math.pi * f * t)))


def phase_lags(theta: np.ndarray, dt: float) -> tuple[float, np.ndarray]:
    """(f0, lags): the front joint's dominant frequency f0 (Hz) and, for each adjacent pair,
    the phase (deg) by which the rear joint lags the front one at f0 (NaN at f0 = 0)."""
    th = _window(theta, dt)
    f0 = dominant_frequency(th[:, 0], dt)
    n = th.shape[1]
    if f0 == 0.0:
        return 0.0, np.full(n - 1, math.nan)
    X = [_dft(th[:, j], f0, dt) for j in range(n)]
    lags = np.array([-math.degrees(np.angle(np.conj(X[j]) * X[j + 1])) for j in range(n - 1)])
    lags[lags <= -180.0] += 360.0
    return f0, lags


def periodicity(x: np.ndarray, dt: float, f0: float) -> float:
    """The normalised autocorrelation of x at the lag nearest 1/f0 (0 without oscillation)."""
    x = np.asarray(x, dtype=float) - np.mean(x)
    if f0 <= 0 or not np.any(x):
        return 0.0
    lag = int(round(1.0 / (f0 * dt)))
    if lag <= 0 or lag >= x.size - 1:
        return 0.0
    a, b = x[:-lag], x[lag:]
    den = math.sqrt(float(np.dot(a, a)) * float(np.dot(b, b)))
    return float(np.dot(a, b) / den) if den > 0 else 0.0


def gait_measures(theta: np.ndarray, dt: float) -> dict:
    """RULES.md's measures of an episode's joint angles theta (steps, joints), rad."""
    th = _window(theta, dt)
    f0, lags = phase_lags(theta, dt)
    lo, hi = np.percentile(th, [5, 95], axis=0)
    return {
        "f0_hz": [dominant_frequency(th[:, j], dt) for j in range(th.shape[1])],
        "amplitude_5_95_deg": np.degrees(0.5 * (hi - lo)).tolist(),
        "periodicity": periodicity(th[:, 0], dt, f0),
        "phase_lag_deg": lags.tolist(),
    }


def swimming_numbers(
    x: np.ndarray, tail_z: np.ndarray, tail_f0: float, dt: float, body_length: float
) -> dict:
    """The Strouhal number and the stride of a swimming fish over the episode's last 4 s:
    x (T,) its forward displacement, tail_z (T,) the height of its trailing edge, tail_f0 the tail
    joint's dominant frequency (Hz). St = f A / U with A the trailing edge's peak-to-peak
    excursion and U the mean forward speed (Taylor et al. 2003); the stride U / (f L) is the
    distance per tail beat in body lengths. NaN where the fish does not beat or does not move
    forward."""
    k = max(2, int(round(WINDOW_S / dt)))
    xs, zs = np.asarray(x, float)[-k:], np.asarray(tail_z, float)[-k:]
    speed = (xs[-1] - xs[0]) / ((xs.size - 1) * dt)
    excursion = float(zs.max() - zs.min())
    ok = tail_f0 > 0 and speed > 0
    return {
        "speed_m_s": float(speed),
        "tail_excursion_m": excursion,
        "strouhal": tail_f0 * excursion / speed if ok else math.nan,
        "stride_body_lengths": speed / (tail_f0 * body_length) if ok else math.nan,
    }
