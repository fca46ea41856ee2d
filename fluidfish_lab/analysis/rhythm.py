"""What a joint does over an episode: its dominant frequency and its amplitude (pure numpy)."""

from __future__ import annotations

import numpy as np

__all__ = ["joint_rhythm"]


def joint_rhythm(theta: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Dominant frequency (n,) in Hz and amplitude (n,) in degrees of joint angles theta (T, n)
    rad.

    Both are read from the second half of the episode (the start-up transient left out). The
    frequency is the peak of the spectrum of theta minus its mean, refined by parabolic
    interpolation between bins (resolution 1/(T dt) otherwise); 0 for a joint that moves
    less than 0.001 deg. The amplitude is half the peak-to-peak range.
    """
    th = np.asarray(theta, dtype=float)
    th = th[th.shape[0] // 2 :]
    amp = np.degrees(0.5 * (th.max(axis=0) - th.min(axis=0)))
    x = th - th.mean(axis=0)
    n = x.shape[0]
    spec = np.abs(np.fft.rfft(x * np.hanning(n)[:, None], axis=0))
    freq = np.zeros(th.shape[1])
    for j in range(th.shape[1]):
        s = spec[:, j]
        if n < 4 or amp[j] < 1e-3:  # a joint held still (numerical jitter only)
            continue
        k = 1 + int(np.argmax(s[1:]))
        shift = 0.0
        if 1 <= k < len(s) - 1:
            a, b, c = s[k - 1], s[k], s[k + 1]
            denom = a - 2 * b + c
            shift = 0.5 * (a - c) / denom if denom != 0 else 0.0
        freq[j] = (k + shift) / (n * dt)
    return freq, amp
