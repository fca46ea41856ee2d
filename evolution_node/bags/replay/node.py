"""The replay node (`fluidfish replay BAG`): publishes a bag's messages onto their topics.

Messages go out in recorded order at their recorded spacing divided by `rate` (the bag's
/clock messages with them, so `use_sim_time` clients follow the bag's time), the same CDR bytes
that were recorded, each topic with the QoS it was recorded with (so transient-local
subscribers of /generation_stats get the replayed history). `loop` starts over at the end;
`topics` keeps only the named ones.
"""

from __future__ import annotations

import importlib
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

__all__ = ["replay"]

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
        log("fluidfish replay: nothing to publish (no message on the chosen topics)")
        return 0
    t_first, t_last = events[0][0], events[-1][0]
    span = (t_last - t_first) / 1e9
    if start_offset > span:
        raise ValueError(
            f"--start-offset {start_offset:g} s is past the bag's last message ({span:.3f} s in)"
        )
    first = t_first + int(round(start_offset * 1e9))
    events = [e for e in events if e[0] >= first]
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("fluidfish_replay")
    published = 0
    try:
        pubs = {}
        for topic in {e[1] for e in events}:
            pkg, kind, name = bag.types[topic].split("/")
            cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
            pubs[topic] = node.create_publisher(cls, topic, _qos(bag.offered_qos(topic)))
        clock = node.create_publisher(Clock, "/clock", QOS) if clock_hz else None

        def emit(t: int, topic: str, data) -> None:
            pubs[topic].publish(data)
            if sink is not None:
                sink(topic, data, t)

        if wait_subscribers > 0:
            log(
                f"fluidfish replay: waiting up to {wait_subscribers:g} s for a subscriber on "
                f"each of {', '.join(sorted(pubs))}"
            )
            deadline = time.monotonic() + wait_subscribers
            while time.monotonic() < deadline and not all(
                p.get_subscription_count() for p in pubs.values()
            ):
                time.sleep(0.05)
            lonely = sorted(t for t, p in pubs.items() if not p.get_subscription_count())
            if lonely:
                log(
                    f"fluidfish replay: no subscriber on {', '.join(lonely)} after "
                    f"{wait_subscribers:g} s; playing anyway"
                )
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
        while True:
            sched = Schedule(t_first, rate, start_offset)
            if start_paused:
                sched.pause()
            span_played = (t_last - sched.t0) / 1e9
            next_clock = next_progress = time.monotonic()
            i = 0
            while i < len(events):
                for key in keys.read() if keys is not None else ():
                    if key == " ":
                        sched.toggle()
                    elif key in ("s", "right") and sched.paused:
                        sched.step_to(events[i][0])
                        emit(*events[i])
                        published += 1
                        i += 1
                        if i == len(events):
                            break
                if i == len(events):
                    break
                now = time.monotonic()
                t, topic, data = events[i]
                if not sched.paused and now >= sched.due(t):
                    emit(t, topic, data)
                    published += 1
                    i += 1
                    continue
                if clock is not None and now >= next_clock:
                    ns = max(sched.bag_time(now), sched.t0)
                    msg = Clock()
                    msg.clock.sec, msg.clock.nanosec = divmod(ns, 10**9)
                    clock.publish(msg)
                    if sink is not None:
                        sink("/clock", serialize_message(msg), ns)
                    next_clock += 1.0 / clock_hz
                if progress is not None and now >= next_progress:
                    played_s = (min(sched.bag_time(now), t_last) - sched.t0) / 1e9
                    progress(
                        progress_line(
                            published, len(events), played_s, span_played, rate, sched.paused
                        )
                    )
                    next_progress += 1.0
                wake = min(
                    sched.due(t) if not sched.paused else now + 0.05,
                    next_clock if clock is not None else now + 0.05,
                    next_progress if progress is not None else now + 0.05,
                    now + 0.05,
                )
                if wake > now:
                    time.sleep(wake - now)
            if not loop:
                break
            start_paused = False
        if progress is not None:
            progress(progress_line(published, len(events), span_played, span_played, rate, False))
        for p in pubs.values():
            p.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return published
