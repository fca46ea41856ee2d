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
) -> int:
    """Publish the messages of `bag` (a raw RunBag); return how many were published."""
    events = sorted(
        (
            (t, topic, data)
            for topic, msgs in bag.messages.items()
            if topics is None or topic in topics
            for t, data in msgs
        ),
        key=lambda e: e[0],
    )
    if not events:
        log("fluidfish replay: nothing to publish (no message on the chosen topics)")
        return 0
    rclpy.init()
    node = rclpy.create_node("fluidfish_replay")
    published = 0
    try:
        pubs = {}
        for topic in {e[1] for e in events}:
            pkg, kind, name = bag.types[topic].split("/")
            cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
            pubs[topic] = node.create_publisher(cls, topic, _qos(bag.offered_qos(topic)))
        deadline = time.monotonic() + wait_subscribers
        while time.monotonic() < deadline and not all(
            p.get_subscription_count() for p in pubs.values()
        ):
            time.sleep(0.05)
        log(
            f"fluidfish replay: {len(events)} messages on {len(pubs)} topics, rate {rate}"
            + (", looping" if loop else "")
        )
        while True:
            start, t_first = time.monotonic(), events[0][0]
            for t, topic, data in events:
                due = start + (t - t_first) / 1e9 / rate
                pause = due - time.monotonic()
                if pause > 0:
                    time.sleep(pause)
                pubs[topic].publish(data)
                published += 1
            if not loop:
                break
        for p in pubs.values():
            p.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return published
