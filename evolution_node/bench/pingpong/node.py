"""Bare rclpy ping-pong (the transport baseline for the lockstep benchmark).

`python -m evolution_node.bench.pingpong.node echo` answers every JointState on `ping` with a
JointCommands on `pong` (the lockstep's two message types); `... ping N FISH JOINTS` sends N messages of the lockstep's sizes,
one at a time, and prints the median round trip in seconds. Same QoS as the lockstep streams.
"""
from __future__ import annotations

import sys
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from msgs_spec.msg import JointCommands

from fluidfish.node import LOCKSTEP_QOS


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


def ping(count: int, fish: int, joints: int) -> None:
    rclpy.init()
    node = rclpy.create_node("bench_ping")
    got = threading.Event()
    node.create_subscription(JointCommands, "pong", lambda m: got.set(), LOCKSTEP_QOS)
    pub = node.create_publisher(JointState, "ping", LOCKSTEP_QOS)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    threading.Thread(target=ex.spin, daemon=True).start()
    while pub.get_subscription_count() == 0:
        time.sleep(0.05)
    time.sleep(0.5)
    msg = JointState()
    msg.name = [f"fish{k}/joint{i}" for k in range(fish) for i in range(joints)]
    msg.position = [0.0] * (fish * joints)
    msg.velocity = [0.0] * (fish * joints)
    times = []
    for _ in range(count):
        got.clear()
        t = time.perf_counter()
        pub.publish(msg)
        if got.wait(2.0):
            times.append(time.perf_counter() - t)
    print(float(np.median(times)), flush=True)
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    if sys.argv[1] == "echo":
        echo()
    else:
        ping(*(int(a) for a in sys.argv[2:5]))
