"""Pacing the live episode streams for people who watch them (parameter `watch_rate`).

An evolution computes a generation's best episode in a fraction of its simulated time, so its
streams (`best/joint_states`, `best/fish_poses`, `best/markers`, ...) would arrive as a burst of
hundreds of messages in well under a second. A `Pacer` publishes each message at its place on
the episode's timeline divided by the rate (1 = as fast as the fish swims), on its own thread, so
the evolution never waits for a watcher. While one episode plays, the newest one that arrives
waits; an older waiting one is dropped (`dropped` counts them): a watcher sees the newest best
fish, always whole, never a mixture. The bag is not paced: it gets every episode, as before.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Sequence

__all__ = ["Pacer"]

#: (bag time in ns, publish) pairs of one episode, in time order.
Episode = Sequence[tuple[int, Callable[[], None]]]


class Pacer:
    """Plays offered episodes one after another at `rate` x their recorded timing."""

    def __init__(self, rate: float) -> None:
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate!r}")
        self.rate = rate
        self._cond = threading.Condition()
        self._waiting: Episode | None = None
        self._playing = False
        self._closed = False
        self.played = 0  # episodes published whole
        self.dropped = 0  # episodes replaced by a newer one before they started
        self.error: BaseException | None = None
        # A daemon, on purpose: it is made before the evolution node's constructor can still fail
        # (a results folder refused), and then nobody closes it. Between publishes it waits on a
        # Python condition, not inside rclpy (a daemon thread frozen inside an rclpy wait at the
        # interpreter's exit is what aborted a process once); its only rclpy calls are publishes.
        self._thread = threading.Thread(target=self._loop, name="watch-pacer", daemon=True)
        self._thread.start()

    def offer(self, episode: Episode) -> None:
        """Queue an episode to play next (replacing one that has not started)."""
        if not episode:
            return
        with self._cond:
            if self._closed:
                return
            if self._waiting is not None:
                self.dropped += 1
            self._waiting = list(episode)
            self._cond.notify()

    def idle(self) -> bool:
        """Nothing playing and nothing waiting."""
        with self._cond:
            return self._waiting is None and not self._playing

    def close(self, timeout: float = 5.0) -> None:
        """Stop: the episode playing ends where it is, a waiting one is not played."""
        with self._cond:
            self._closed = True
            self._waiting = None
            self._cond.notify()
        self._thread.join(timeout)

    def _loop(self) -> None:
        try:
            while True:
                with self._cond:
                    while self._waiting is None and not self._closed:
                        self._cond.wait()
                    if self._closed:
                        return
                    episode, self._waiting, self._playing = self._waiting, None, True
                t0_ns, start = episode[0][0], time.monotonic()
                for t_ns, publish in episode:
                    due = start + (t_ns - t0_ns) / 1e9 / self.rate
                    with self._cond:  # sleep until due, waking at once on close
                        while not self._closed and (wait := due - time.monotonic()) > 0:
                            self._cond.wait(wait)
                        if self._closed:
                            return
                    publish()
                with self._cond:
                    self._playing = False
                    self.played += 1
        except BaseException as exc:  # noqa: BLE001 - kept for the node to report, not lost
            self.error = exc
            with self._cond:
                self._playing = False
