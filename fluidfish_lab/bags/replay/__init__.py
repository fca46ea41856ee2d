"""`fluidfish replay`: a bag's messages back onto ROS topics, as `ros2 bag play` would.

This module is the player's clock, without ROS (`node.py` publishes): the schedule of a bag's
messages at a rate from a start offset, pause and single steps, the progress line, and the
keys of a terminal (space pauses and resumes, `s` or the right arrow publishes the next message
while paused, as `ros2 bag play`'s keys do).
"""

from __future__ import annotations

import os
import select
import sys
import time

__all__ = ["Schedule", "Keys", "progress_line"]


class Schedule:
    """When each message is due: bag time `t` (ns) plays at wall time start + (t - t0) / rate,
    t0 = the first message's time + `offset` (s); a pause shifts everything after it."""

    def __init__(self, t_first: int, rate: float, offset: float = 0.0) -> None:
        self.rate = rate
        self.t0 = t_first + int(round(offset * 1e9))
        self.start = time.monotonic()
        self.paused_at: float | None = None

    def due(self, t: int) -> float:
        """Wall time (time.monotonic) at which the message of bag time t is due."""
        return self.start + (t - self.t0) / 1e9 / self.rate

    def bag_time(self, now: float | None = None) -> int:
        """The bag time (ns) playing at wall time `now` (now if not given; held while paused)."""
        now = self.paused_at if self.paused_at is not None else (now or time.monotonic())
        return self.t0 + int((now - self.start) * self.rate * 1e9)

    @property
    def paused(self) -> bool:
        return self.paused_at is not None

    def pause(self) -> None:
        if self.paused_at is None:
            self.paused_at = time.monotonic()

    def resume(self) -> None:
        if self.paused_at is not None:
            self.start += time.monotonic() - self.paused_at
            self.paused_at = None

    def toggle(self) -> None:
        self.resume() if self.paused else self.pause()

    def step_to(self, t: int) -> None:
        """While paused: make the message of bag time t due now (the schedule follows it)."""
        now = time.monotonic()
        self.start = now - (t - self.t0) / 1e9 / self.rate
        self.paused_at = now


def progress_line(played: int, total: int, bag_s: float, span_s: float, rate: float, paused):
    """`[paused] 12.3 / 30.0 s of the bag (41 %), 1 234 of 9 030 messages, 4.4 s left`."""
    left = max(0.0, span_s - bag_s) / rate
    share = 100 * bag_s / span_s if span_s > 0 else 100.0
    state = "[paused]  " if paused else "[playing] "
    return (
        f"{state}{bag_s:.1f} / {span_s:.1f} s of the bag ({share:.0f} %), {played} of {total} "
        f"messages, {left:.1f} s left"
    )


class Keys:
    """A terminal's keys, read without waiting (cbreak mode while open; restored on close).
    Not a terminal: no keys, and nothing changed."""

    def __init__(self, stream=None) -> None:
        self.stream = stream if stream is not None else sys.stdin
        self._saved = None
        try:
            self.fd = self.stream.fileno()
            self.active = os.isatty(self.fd)
        except (AttributeError, OSError, ValueError):
            self.fd, self.active = -1, False
        if self.active:
            import termios
            import tty

            self._saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd)

    def read(self) -> list[str]:
        """The keys pressed since the last read: " " (space), "s", "right" (the arrow)."""
        if not self.active:
            return []
        out, data = [], b""
        while select.select([self.fd], [], [], 0)[0]:
            chunk = os.read(self.fd, 64)
            if not chunk:
                break
            data += chunk
        text = data.decode(errors="ignore").replace("\x1b[C", "\x00")
        for ch in text:
            out.append("right" if ch == "\x00" else ch)
        return out

    def close(self) -> None:
        if self._saved is not None:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None
