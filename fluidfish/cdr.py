"""The lockstep's two messages as CDR bytes, written and read without rclpy's message classes.

Per control step the simulator publishes a sensor_msgs/JointState and the controller answers
with a msgs_spec/JointCommands. Through rclpy's typed path every message is converted between
Python objects and C structs on both ends: the 60 joint names of a 30-fish batch alone are 60
Python strings a step. Publishing serialized bytes (`Publisher.publish(bytes)`) and taking them
(`create_subscription(..., raw=True)`) skips that: a ping-pong of these messages took 0.10-0.15
ms a round trip raw against 0.24-0.31 ms typed on this machine (`make bench` prints both).

The writers build each message once per batch shape and then only patch the stamp, the step
and the numbers in place; the readers find the arrays by walking the CDR layout, and re-walk the
joint names only when they change. The layout is the ROS 2 default, XCDR1 little-endian
(encapsulation 00 01 00 00), alignment counted from after the 4-byte encapsulation header;
tests check every writer byte for byte against rosbags' independent serializer, and every
reader on messages rosbags wrote. Pure Python and numpy; no ROS import.
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = [
    "CDRError",
    "JointStateWriter",
    "JointStateReader",
    "JointCommandsWriter",
    "read_joint_commands",
    "clock",
]

_HEADER = b"\x00\x01\x00\x00"  # CDR little-endian
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_STAMP = struct.Struct("<iI")


class CDRError(ValueError):
    """Bytes that are not a well-formed message of the expected type."""


class _Buffer:
    def __init__(self) -> None:
        self.b = bytearray(_HEADER)

    def align(self, n: int) -> None:
        self.b += b"\x00" * (-(len(self.b) - 4) % n)

    def u32(self, v: int) -> int:
        self.align(4)
        at = len(self.b)
        self.b += _U32.pack(v)
        return at

    def u64(self, v: int) -> int:
        self.align(8)
        at = len(self.b)
        self.b += _U64.pack(v)
        return at

    def string(self, s: str) -> None:
        data = s.encode()
        self.u32(len(data) + 1)
        self.b += data + b"\x00"

    def doubles(self, count: int) -> int:
        """A float64 sequence of `count` zeros; returns the offset of its first value."""
        self.u32(count)
        if count:  # an empty sequence has no element to align (fastcdr, rosbags)
            self.align(8)
        at = len(self.b)
        self.b += bytes(8 * count)
        return at


def clock(sec: int, nanosec: int) -> bytes:
    """rosgraph_msgs/Clock."""
    return _HEADER + _STAMP.pack(sec, nanosec)


class JointStateWriter:
    """sensor_msgs/JointState with fixed joint names and frame: pack(stamp, theta, omega) ->
    bytes."""

    def __init__(self, names, frame_id: str = "world") -> None:
        buf = _Buffer()
        buf.b += _STAMP.pack(0, 0)
        buf.string(frame_id)
        buf.u32(len(names))
        for name in names:
            buf.string(name)
        self.count = len(names)
        self._pos = buf.doubles(self.count)
        self._vel = buf.doubles(self.count)
        buf.u32(0)  # effort: empty
        self._template = bytes(buf.b)

    def pack(self, sec: int, nanosec: int, theta: np.ndarray, omega: np.ndarray) -> bytes:
        b = bytearray(self._template)
        _STAMP.pack_into(b, 4, sec, nanosec)
        n = 8 * self.count
        b[self._pos : self._pos + n] = np.ascontiguousarray(theta, dtype="<f8").tobytes()
        b[self._vel : self._vel + n] = np.ascontiguousarray(omega, dtype="<f8").tobytes()
        if len(b) != len(self._template):
            raise ValueError(f"expected {self.count} positions and velocities")
        return bytes(b)


def _check(data: bytes, end: int, what: str) -> None:
    if end > len(data):
        raise CDRError(f"truncated {what}: {len(data)} bytes")


def _u32(data: bytes, at: int, what: str) -> tuple[int, int]:
    at += -(at - 4) % 4
    _check(data, at + 4, what)
    return _U32.unpack_from(data, at)[0], at + 4


def _skip_string(data: bytes, at: int, what: str) -> int:
    n, at = _u32(data, at, what)
    _check(data, at + n, what)
    return at + n


def _doubles(data: bytes, at: int, what: str) -> tuple[np.ndarray, int]:
    n, at = _u32(data, at, what)
    if n:
        at += -(at - 4) % 8
    _check(data, at + 8 * n, what)
    return np.frombuffer(data, dtype="<f8", count=n, offset=at), at + 8 * n


class JointStateReader:
    """read(bytes) -> (stamp (sec, nanosec), positions, velocities), numpy views into the bytes.
    Remembers the last message's names block: while it is unchanged it is not walked again."""

    def __init__(self) -> None:
        self._names: bytes | None = None
        self._names_at = 0

    def read(self, data: bytes) -> tuple[tuple[int, int], np.ndarray, np.ndarray]:
        if data[:4] != _HEADER:
            raise CDRError("not little-endian CDR")
        _check(data, 12, "JointState")
        stamp = _STAMP.unpack_from(data, 4)
        start = _skip_string(data, 12, "JointState frame_id")
        names = self._names
        if names is not None and data.startswith(names, start):
            at = start + len(names)
        else:
            count, at = _u32(data, start, "JointState names")
            for _ in range(count):
                at = _skip_string(data, at, "JointState name")
            self._names = bytes(data[start:at])
        position, at = _doubles(data, at, "JointState position")
        velocity, at = _doubles(data, at, "JointState velocity")
        return stamp, position, velocity


class JointCommandsWriter:
    """msgs_spec/JointCommands of one episode's batch: pack(stamp, step, targets) -> bytes;
    `sender` is the answering controller's instance id (0: none)."""

    def __init__(
        self, episode: int, fish: int, joints: int, frame_id: str = "world", sender: int = 0
    ) -> None:
        buf = _Buffer()
        buf.b += _STAMP.pack(0, 0)
        buf.string(frame_id)
        buf.u32(episode)
        self._step = buf.u32(0)
        buf.u32(fish)
        buf.u32(joints)
        buf.u64(sender)
        self.count = fish * joints
        self._targets = buf.doubles(self.count)
        self._template = bytes(buf.b)

    def pack(self, sec: int, nanosec: int, step: int, targets: np.ndarray) -> bytes:
        b = bytearray(self._template)
        _STAMP.pack_into(b, 4, sec, nanosec)
        _U32.pack_into(b, self._step, step)
        n = 8 * self.count
        b[self._targets : self._targets + n] = np.ascontiguousarray(targets, dtype="<f8").tobytes()
        if len(b) != len(self._template):
            raise ValueError(f"expected {self.count} targets")
        return bytes(b)


def read_joint_commands(
    data: bytes,
) -> tuple[tuple[int, int], int, int, int, int, np.ndarray, int]:
    """bytes -> (stamp (sec, nanosec), episode, step, fish, joints, targets (a numpy view),
    sender)."""
    if data[:4] != _HEADER:
        raise CDRError("not little-endian CDR")
    _check(data, 12, "JointCommands")
    stamp = _STAMP.unpack_from(data, 4)
    at = _skip_string(data, 12, "JointCommands frame_id")
    episode, at = _u32(data, at, "JointCommands episode")
    step, at = _u32(data, at, "JointCommands step")
    fish, at = _u32(data, at, "JointCommands fish")
    joints, at = _u32(data, at, "JointCommands joints")
    at += -(at - 4) % 8
    _check(data, at + 8, "JointCommands sender")
    sender = _U64.unpack_from(data, at)[0]
    targets, _ = _doubles(data, at + 8, "JointCommands targets")
    return stamp, episode, step, fish, joints, targets, sender
