"""Bare rclpy ping-pong (the transport baseline for the lockstep benchmark).

`python -m fluidfish_lab.bench.pingpong.node echo` answers every JointState on `ping` with a
JointCommands on `pong` (the lockstep's two message types); `... ping N FISH JOINTS` sends N
messages of the lockstep's sizes,
one at a time, and prints the median round trip in seconds. Same QoS as the lockstep streams.
Both ends use rclpy's executors (a spinning thread, `rclpy.spin`); `echo-raw` / `ping-raw` take
the messages with `fluidfish.node.MessageTaker` instead (a wait set and a take, no executor);
`echo-cdr` / `ping-cdr` also send and take them as CDR bytes (`fluidfish.cdr`, no rclpy message
conversion): the lockstep's own path, and rclpy's transport floor.
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from fluidfish import cdr
from fluidfish.node import LOCKSTEP_QOS, MessageTaker
from msgs_spec.msg import JointCommands


def echo() -> None:
    rclpy.init()
    node = rclpy.create_node("bench_echo")
    pub = node.create_publisher(JointCommands, "pong", LOCKSTEP_QOS)
    reply = JointCommands()

    def on_ping(msg):
        reply.header.stamp = msg.header.stamp
        reply.targets = msg.position
        pub.publish(reply)

    node.create_subscription(JointState, "ping", on_ping, LOCKSTEP_QOS)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass


def echo_raw() -> None:
    rclpy.init()
    node = rclpy.create_node("bench_echo")
    pub = node.create_publisher(JointCommands, "pong", LOCKSTEP_QOS)
    taker = MessageTaker(
        node.create_subscription(JointState, "ping", lambda m: None, LOCKSTEP_QOS), node.context
    )
    reply = JointCommands()
    try:
        while rclpy.ok():
            msg = taker.take(0.5)
            if msg is not None:
                reply.header.stamp = msg.header.stamp
                reply.targets = msg.position
                pub.publish(reply)
    except (KeyboardInterrupt, RuntimeError):
        pass


def echo_cdr() -> None:
    rclpy.init()
    node = rclpy.create_node("bench_echo")
    pub = node.create_publisher(JointCommands, "pong", LOCKSTEP_QOS)
    taker = MessageTaker(
        node.create_subscription(JointState, "ping", lambda m: None, LOCKSTEP_QOS, raw=True),
        node.context,
    )
    reader, writer = cdr.JointStateReader(), None
    try:
        while rclpy.ok():
            raw = taker.take(0.5)
            if raw is not None:
                stamp, position, _ = reader.read(raw)
                if writer is None or writer.count != position.size:
                    writer = cdr.JointCommandsWriter(0, position.size, 1)
                pub.publish(writer.pack(stamp[0], stamp[1], 0, position))
    except (KeyboardInterrupt, RuntimeError):
        pass


def ping_cdr(count: int, fish: int, joints: int) -> None:
    rclpy.init()
    node = rclpy.create_node("bench_ping")
    taker = MessageTaker(
        node.create_subscription(JointCommands, "pong", lambda m: None, LOCKSTEP_QOS, raw=True),
        node.context,
    )
    pub = node.create_publisher(JointState, "ping", LOCKSTEP_QOS)
    writer = cdr.JointStateWriter(
        [f"fish{k}/joint{i}" for k in range(fish) for i in range(joints)]
    )
    zeros = np.zeros(fish * joints)

    def answered() -> bool:
        raw = taker.take(2.0)
        return raw is not None and cdr.read_joint_commands(raw)[5].size == fish * joints

    while pub.get_subscription_count() == 0:
        time.sleep(0.05)
    time.sleep(0.5)
    times = []
    for k in range(count):
        t = time.perf_counter()
        pub.publish(writer.pack(0, k, zeros, zeros))
        if answered():
            times.append(time.perf_counter() - t)
    print(float(np.median(times)), flush=True)
    taker.destroy()
    node.destroy_node()
    rclpy.try_shutdown()


def _lockstep_state(fish: int, joints: int) -> JointState:
    msg = JointState()
    msg.name = [f"fish{k}/joint{i}" for k in range(fish) for i in range(joints)]
    msg.position = [0.0] * (fish * joints)
    msg.velocity = [0.0] * (fish * joints)
    return msg


def _round_trips(pub, msg, count: int, answered) -> None:
    """Once the echo is matched: publish `msg` `count` times, each after the last was answered
    (`answered()` waits for it), and print the median round trip in seconds."""
    while pub.get_subscription_count() == 0:
        time.sleep(0.05)
    time.sleep(0.5)
    times = []
    for _ in range(count):
        t = time.perf_counter()
        pub.publish(msg)
        if answered():
            times.append(time.perf_counter() - t)
    print(float(np.median(times)), flush=True)


def ping_raw(count: int, fish: int, joints: int) -> None:
    rclpy.init()
    node = rclpy.create_node("bench_ping")
    taker = MessageTaker(
        node.create_subscription(JointCommands, "pong", lambda m: None, LOCKSTEP_QOS), node.context
    )
    pub = node.create_publisher(JointState, "ping", LOCKSTEP_QOS)
    _round_trips(pub, _lockstep_state(fish, joints), count, lambda: taker.take(2.0) is not None)
    taker.destroy()
    node.destroy_node()
    rclpy.try_shutdown()


def ping(count: int, fish: int, joints: int) -> None:
    rclpy.init()
    node = rclpy.create_node("bench_ping")
    got = threading.Event()
    node.create_subscription(JointCommands, "pong", lambda m: got.set(), LOCKSTEP_QOS)
    pub = node.create_publisher(JointState, "ping", LOCKSTEP_QOS)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    threading.Thread(target=ex.spin, daemon=True).start()

    def answered() -> bool:
        ok = got.wait(2.0)
        got.clear()
        return ok

    _round_trips(pub, _lockstep_state(fish, joints), count, answered)
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    mode = sys.argv[1]
    if mode.startswith("echo"):
        {"echo": echo, "echo-raw": echo_raw, "echo-cdr": echo_cdr}[mode]()
    else:
        {"ping": ping, "ping-raw": ping_raw, "ping-cdr": ping_cdr}[mode](
            *(int(a) for a in sys.argv[2:5])
        )
