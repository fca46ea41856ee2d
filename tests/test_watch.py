"""watch_rate: the live episode streams paced at sim speed for people who watch (the bag is
not)."""

from __future__ import annotations

import threading
import time

import pytest

from evolution_node.config import EvolutionConfig
from evolution_node.watch import Pacer
from fluidfish.params import ConfigError

DT_NS = 10_000_000  # 10 ms between recorded messages


def episode(tag: str, n: int, log: list, gate: threading.Event | None = None):
    def publish(i):
        def go():
            if gate is not None and i == 0:
                gate.wait(10)
            log.append((tag, i, time.monotonic()))

        return go

    return [(1_000_000_000 + i * DT_NS, publish(i)) for i in range(n)]


def test_one_episode_is_published_whole_in_order_and_never_faster_than_its_rate():
    log: list = []
    pacer = Pacer(rate=2.0)
    try:
        pacer.offer(episode("a", 21, log))
        deadline = time.monotonic() + 30
        while len(log) < 21 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        pacer.close()
    assert [(t, i) for t, i, _ in log] == [("a", i) for i in range(21)]
    # 20 gaps of 10 ms at twice sim speed: at least 0.1 s from first to last (a burst takes ~0).
    assert log[-1][2] - log[0][2] >= 20 * DT_NS / 1e9 / 2.0 * 0.99
    assert pacer.played == 1 and pacer.dropped == 0


def test_while_one_plays_the_newest_waits_and_older_waiting_ones_are_skipped():
    log: list = []
    gate = threading.Event()
    pacer = Pacer(rate=100.0)
    try:
        pacer.offer(episode("a", 5, log, gate))  # holds at its first message until the gate opens
        time.sleep(0.1)
        pacer.offer(episode("b", 5, log))  # waits ...
        pacer.offer(episode("c", 5, log))  # ... and is replaced by c
        gate.set()
        deadline = time.monotonic() + 30
        while len(log) < 10 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.1)
    finally:
        pacer.close()
    assert [(t, i) for t, i, _ in log] == [("a", i) for i in range(5)] + [
        ("c", i) for i in range(5)
    ]
    assert pacer.played == 2 and pacer.dropped == 1 and pacer.idle()


def test_close_stops_a_playing_episode_and_later_offers_are_ignored():
    log: list = []
    pacer = Pacer(rate=0.01)  # 1 s between messages
    pacer.offer(episode("a", 3, log))
    deadline = time.monotonic() + 10
    while not log and time.monotonic() < deadline:
        time.sleep(0.01)
    pacer.close()
    pacer.offer(episode("b", 3, log))
    time.sleep(0.05)
    assert [(t, i) for t, i, _ in log] == [("a", 0)]
    assert not pacer._thread.is_alive()


def test_a_publish_that_raises_is_kept_for_the_node_to_report():
    def boom():
        raise RuntimeError("publisher gone")

    pacer = Pacer(rate=10.0)
    pacer.offer([(0, boom)])
    deadline = time.monotonic() + 10
    while pacer.error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    pacer.close()
    assert isinstance(pacer.error, RuntimeError) and "publisher gone" in str(pacer.error)


def test_watch_rate_is_declared_validated_and_needs_a_bag():
    with pytest.raises(ConfigError, match="watch_rate"):
        EvolutionConfig(watch_rate=-1.0, bag="b")
    with pytest.raises(ConfigError, match="set bag too"):
        EvolutionConfig(watch_rate=1.0)
    with pytest.raises(ConfigError, match="watch_rate"):
        EvolutionConfig(watch_rate=1001.0, bag="b")  # above the declared range
    with pytest.raises(ValueError):
        Pacer(rate=0.0)
