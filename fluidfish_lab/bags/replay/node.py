"""The replay node (`fluidfish replay BAG`): publishes a bag's messages onto their topics.

Messages go out in recorded order at their recorded spacing divided by `rate` (the bag's
/clock messages with them, so `use_sim_time` clients follow the bag's time), the same CDR bytes
that were recorded, each topic with the QoS it was recorded with (so transient-local
subscribers of /generation_stats get the replayed history). `loop` starts over at the end;
`topics` keeps only the named ones.
"""

from __future__ import annotations

import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from fluidfish import timeline
from fluidfish.interfaces import message_class

__all__ = ["replay"]

#: s between two looks for subscribers
POLL_S = 0.05
#: s the last messages may take to reach every subscriber before the replay ends
ACKED_WAIT_S = 5.0

QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)  # when the bag records none


def _qos(profile: dict | None) -> QoSProfile:
    """A publisher QoS from a QoS profile recorded in a bag (rosbag2's keys), as ros2 bag play
    does."""
    if not profile:
        return QOS
    history = (
        HistoryPolicy.KEEP_ALL if profile.get("history") == "keep_all" else HistoryPolicy.KEEP_LAST
    )
    return QoSProfile(
        history=history,
        depth=max(1, int(profile.get("depth") or 1)),
        reliability=(
            ReliabilityPolicy.BEST_EFFORT
            if profile.get("reliability") == "best_effort"
            else ReliabilityPolicy.RELIABLE
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL
            if profile.get("durability") == "transient_local"
            else DurabilityPolicy.VOLATILE
        ),
    )


def _events(bag, topics, clock_hz: float, start_offset: float) -> tuple[list, int, int]:
    """The messages to publish, (t, topic, data) in bag-time order from `start_offset` s into
    the bag, and the bag's first and last times (ns) on the chosen topics; ValueError in one
    line for an offset past the end."""
    events = sorted(
        (
            (t, topic, data)
            for topic, msgs in bag.messages.items()
            if (topics is None or topic in topics) and not (clock_hz and topic == "/clock")
            for t, data in msgs
        ),
        key=lambda e: e[0],
    )
    if not events:
        return [], 0, 0
    t_first, t_last = events[0][0], events[-1][0]
    span = (t_last - t_first) / 1e9
    if start_offset > span:
        raise ValueError(
            f"--start-offset {start_offset:g} s is past the bag's last message ({span:.3f} s in)"
        )
    first = t_first + int(round(start_offset * 1e9))
    return [e for e in events if e[0] >= first], t_first, t_last


def _wait_for_subscribers(pubs: dict, seconds: float, log) -> None:
    """Up to `seconds` for a subscriber on every topic; say which still have none."""
    log(
        f"fluidfish replay: waiting up to {seconds:g} s for a subscriber on "
        f"each of {', '.join(sorted(pubs))}"
    )
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not all(
        p.get_subscription_count() for p in pubs.values()
    ):
        time.sleep(POLL_S)
    lonely = sorted(t for t, p in pubs.items() if not p.get_subscription_count())
    if lonely:
        log(
            f"fluidfish replay: no subscriber on {', '.join(lonely)} after {seconds:g} s; "
            "playing anyway"
        )


class _Player:
    """One pass over the events on a schedule: the keys, the messages when due, /clock and the
    progress line between them."""

    def __init__(self, events, emit, t_last, rate, keys, clock, clock_hz, progress, sink):
        self.events, self.emit, self.t_last, self.rate = events, emit, t_last, rate
        self.keys, self.clock, self.clock_hz = keys, clock, clock_hz
        self.progress, self.sink = progress, sink
        self.published = 0

    def play(self, sched, span_played: float) -> None:
        from . import progress_line

        events, i = self.events, 0
        self.next_clock = self.next_progress = time.monotonic()
        while i < len(events):
            i = self._keys(sched, i)
            if i == len(events):
                break
            now = time.monotonic()
            t = events[i][0]
            if not sched.paused and now >= sched.due(t):
                self._emit(events[i])
                i += 1
                continue
            if self.clock is not None and now >= self.next_clock:
                self._clock(sched, now)
            if self.progress is not None and now >= self.next_progress:
                played_s = (min(sched.bag_time(now), self.t_last) - sched.t0) / 1e9
                self.progress(
                    progress_line(
                        self.published, len(events), played_s, span_played, self.rate, sched.paused
                    )
                )
                self.next_progress += 1.0
            wake = min(
                sched.due(t) if not sched.paused else now + 0.05,
                self.next_clock if self.clock is not None else now + 0.05,
                self.next_progress if self.progress is not None else now + 0.05,
                now + 0.05,
            )
            if wake > now:
                time.sleep(wake - now)

    def _emit(self, event) -> None:
        self.emit(*event)
        self.published += 1

    def _keys(self, sched, i: int) -> int:
        """Space pauses and resumes; `s` or the right arrow publishes the next message while
        paused. The index of the next message."""
        for key in self.keys.read() if self.keys is not None else ():
            if key == " ":
                sched.toggle()
            elif key in ("s", "right") and sched.paused:
                sched.step_to(self.events[i][0])
                self._emit(self.events[i])
                i += 1
                if i == len(self.events):
                    break
        return i

    def _clock(self, sched, now: float) -> None:
        from rosgraph_msgs.msg import Clock

        ns = max(sched.bag_time(now), sched.t0)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = timeline.sec_nanosec(ns)
        self.clock.publish(msg)
        if self.sink is not None:
            self.sink("/clock", serialize_message(msg), ns)
        self.next_clock += 1.0 / self.clock_hz


def replay(
    bag,
    rate: float = 1.0,
    loop: bool = False,
    topics: list[str] | None = None,
    wait_subscribers: float = 0.0,
    log=print,
    delay: float = 0.0,
    start_offset: float = 0.0,
    clock_hz: float = 0.0,
    start_paused: bool = False,
    progress=None,
    keys=None,
    sink=None,
) -> int:
    """Publish the messages of `bag` (a raw RunBag) from `start_offset` s into it; return how
    many were published. clock_hz > 0: /clock is published at that rate with the bag time
    playing (the bag's own /clock messages are left out), as `ros2 bag play --clock`.
    progress(line) gets a progress line every second; keys (replay.Keys) pause, resume and
    step. sink(topic, data, t_ns): also gets every message published (its bag time t_ns; a
    Foxglove server). A Ctrl-C ends the replay (KeyboardInterrupt raised on, after the node is
    gone)."""
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    from . import Schedule, progress_line

    events, t_first, t_last = _events(bag, topics, clock_hz, start_offset)
    if not events:
        log("fluidfish replay: nothing to publish (no message on the chosen topics)")
        return 0
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("fluidfish_replay")
    try:
        pubs = {}
        for topic in {e[1] for e in events}:
            cls = message_class(bag.types[topic])
            pubs[topic] = node.create_publisher(cls, topic, _qos(bag.offered_qos(topic)))
        clock = node.create_publisher(Clock, "/clock", QOS) if clock_hz else None

        def emit(t: int, topic: str, data) -> None:
            pubs[topic].publish(data)
            if sink is not None:
                sink(topic, data, t)

        if wait_subscribers > 0:
            _wait_for_subscribers(pubs, wait_subscribers, log)
        if delay > 0:
            time.sleep(delay)
        log(
            f"fluidfish replay: {len(events)} messages on {len(pubs)} topics, rate {rate}"
            + (f", from {start_offset:g} s" if start_offset else "")
            + (f", /clock at {clock_hz:g} Hz" if clock_hz else "")
            + (", looping" if loop else "")
            + (
                " (space: pause/resume, s or the right arrow: step)"
                if keys and keys.active
                else ""
            )
        )
        player = _Player(events, emit, t_last, rate, keys, clock, clock_hz, progress, sink)
        while True:
            sched = Schedule(t_first, rate, start_offset)
            if start_paused:
                sched.pause()
            span_played = (t_last - sched.t0) / 1e9
            player.play(sched, span_played)
            if not loop:
                break
            start_paused = False
        if progress is not None:
            progress(
                progress_line(player.published, len(events), span_played, span_played, rate, False)
            )
        for p in pubs.values():
            p.wait_for_all_acked(rclpy.duration.Duration(seconds=ACKED_WAIT_S))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return player.published
