"""The simulator's ROS messages as CDR bytes, built without rclpy (rosbags' type system).

One builder per stream, used by the node (it publishes the bytes) and by the recorder (it writes
the same bytes into bags), so a recorded stream and a live one cannot drift apart. The custom
types come from the msgs_spec .msg files installed in the environment (their only source).
"""

from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

from fluidfish import cdr, timeline

__all__ = [
    "typestore",
    "make",
    "serialize",
    "stamp",
    "joint_state",
    "joint_command",
    "pose_array",
    "fluid_forces",
    "markers",
    "clock",
    "msgs_spec_dir",
]


def msgs_spec_dir() -> Path:
    """The installed msgs_spec/msg folder (<prefix>/share/msgs_spec/msg)."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [
        sys.prefix
    ]
    for prefix in prefixes:
        d = Path(prefix) / "share" / "msgs_spec" / "msg"
        if d.is_dir():
            return d
    raise FileNotFoundError(
        "msgs_spec is not installed (no share/msgs_spec/msg under AMENT_PREFIX_PATH "
        "or the venv); run `make setup`"
    )


@lru_cache(maxsize=1)
def typestore():
    """The ROS 2 Jazzy typestore with msgs_spec's messages registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for f in sorted(msgs_spec_dir().glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(), f"msgs_spec/msg/{f.stem}"))
    store.register(types)
    return store


def _default(store, node):
    kind, spec = node
    if kind == 1:  # base
        name = spec[0]
        if name == "string":
            return ""
        if name == "bool":
            return False
        return 0.0 if name.startswith("float") else 0
    if kind == 2:  # nested message
        return make(spec)
    if kind == 3:  # fixed array
        sub, length = spec
        if sub[0] == 1 and sub[1][0] not in ("string", "bool"):
            return np.zeros(length, dtype=_np_type(sub[1][0]))
        return [_default(store, sub) for _ in range(length)]
    sub = spec[0]  # sequence
    if sub[0] == 1 and sub[1][0] not in ("string", "bool"):
        return np.zeros(0, dtype=_np_type(sub[1][0]))
    return []


def _np_type(name: str):
    return {
        "float64": np.float64,
        "float32": np.float32,
        "uint8": np.uint8,
        "int8": np.int8,
        "byte": np.uint8,
        "char": np.uint8,
        "uint16": np.uint16,
        "int16": np.int16,
        "uint32": np.uint32,
        "int32": np.int32,
        "uint64": np.uint64,
        "int64": np.int64,
    }[name]


def make(typename: str, **values):
    """A message of `typename` with the given fields and defaults for the rest."""
    store = typestore()
    fields = store.fielddefs[typename][1]
    for name, node in fields:
        if name not in values:
            values[name] = _default(store, node)
    return store.types[typename](**values)


def serialize(msg) -> bytes:
    """CDR bytes of a rosbags message (equal to rclpy's serialization)."""
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__))


def stamp(t_ns: int):
    """builtin_interfaces/Time from nanoseconds."""
    sec, nanosec = timeline.sec_nanosec(t_ns)
    return make("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)


def header(t_ns: int, frame_id: str):
    """std_msgs/Header at bag time t_ns in frame `frame_id`."""
    return make("std_msgs/msg/Header", stamp=stamp(t_ns), frame_id=frame_id)


def joint_names(fish: int, joints) -> list[str]:
    """Joint names "fish{k}/NAME" (fish-major) of the body's joints `joints` (its URDF's names,
    head first), or of a count: the built-in fish's "joint{i}"."""
    names = [f"joint{i}" for i in range(joints)] if isinstance(joints, int) else list(joints)
    return [f"fish{k}/{name}" for k in range(fish) for name in names]


def body_names(fish: int, bodies) -> list[str]:
    """Body names "fish{k}/NAME" (fish-major; the head first) of the body's links `bodies` (its
    URDF's names), or of a count: the built-in fish's "body{j}"."""
    names = [f"body{j}" for j in range(bodies)] if isinstance(bodies, int) else list(bodies)
    return [f"fish{k}/{name}" for k in range(fish) for name in names]


# The lockstep's three streams are written by fluidfish.cdr, as the nodes publish them live (the
# same writers, so a bag's bytes are the live bytes; tests/test_cdr.py checks them against
# rosbags' serializer).
def clock(t_ns: int) -> bytes:
    return cdr.clock(*timeline.sec_nanosec(t_ns))


def joint_state(t_ns: int, names, theta: np.ndarray, omega: np.ndarray) -> bytes:
    """sensor_msgs/JointState in frame "world"; its step is its stamp's (t0 + step x dt)."""
    return cdr.JointStateWriter(list(names), "world").pack(
        *timeline.sec_nanosec(t_ns), np.ravel(theta), np.ravel(omega)
    )


def joint_command(t_ns: int, episode: int, step: int, targets: np.ndarray) -> bytes:
    """msgs_spec/JointCommands of targets (N, n), fish-major, as the controller sends them in
    answer to the state of `step` (stamp t_ns) of `episode`."""
    N, n = targets.shape
    return cdr.JointCommandsWriter(int(episode), int(N), int(n), "world").pack(
        *timeline.sec_nanosec(t_ns), int(step), targets
    )


def _pose(p, q):
    return make(
        "geometry_msgs/msg/Pose",
        position=make("geometry_msgs/msg/Point", x=p[0], y=p[1], z=p[2]),
        orientation=make("geometry_msgs/msg/Quaternion", x=q[0], y=q[1], z=q[2], w=q[3]),
    )


def _vec(v):
    return make("geometry_msgs/msg/Vector3", x=v[0], y=v[1], z=v[2])


def pose_array(t_ns: int, positions: np.ndarray, orientations: np.ndarray) -> bytes:
    """geometry_msgs/PoseArray of every body's centre of mass (frame "world")."""
    pos, quat = positions.reshape(-1, 3).tolist(), orientations.reshape(-1, 4).tolist()
    return serialize(
        make(
            "geometry_msgs/msg/PoseArray",
            header=header(t_ns, "world"),
            poses=[_pose(p, q) for p, q in zip(pos, quat)],
        )
    )


def fluid_forces(t_ns: int, names, buoyancy, drag, torque) -> bytes:
    """msgs_spec/FluidForces: the force terms on every body (N, N, N m; world frame)."""
    return serialize(
        make(
            "msgs_spec/msg/FluidForces",
            header=header(t_ns, "world"),
            body_names=list(names),
            buoyancy=[_vec(v) for v in buoyancy.reshape(-1, 3).tolist()],
            drag=[_vec(v) for v in drag.reshape(-1, 3).tolist()],
            drag_torque=[_vec(v) for v in torque.reshape(-1, 3).tolist()],
        )
    )


def markers(
    t_ns: int,
    positions: np.ndarray,
    orientations: np.ndarray,
    box_sizes,
    lane_spacing: float = 0.0,
    clear: bool = False,
) -> bytes:
    """visualization_msgs/MarkerArray: one CUBE per body (head orange), at the poses of
    `pose_array` (lane_spacing 0, the default), or fish k moved k x lane_spacing along +y for
    the eye (all fish share the start pose), then no longer on the poses. clear: a DELETEALL
    first (the first state of an episode), so no box of an earlier, larger batch stays.
    box_sizes: each box's full extents (B, 3), m, or one (3,) for all.
    """
    N, B = positions.shape[:2]
    sizes = np.broadcast_to(np.asarray(box_sizes, dtype=float), (B, 3)).tolist()
    out = []
    if clear:
        out.append(
            make("visualization_msgs/msg/Marker", header=header(t_ns, "world"), action=3)
        )  # DELETEALL
    for k in range(N):
        for j in range(B):
            p, q = positions[k, j].tolist(), orientations[k, j].tolist()
            p[1] += k * lane_spacing
            color = (0.9, 0.4, 0.1, 1.0) if j == 0 else (0.2, 0.5, 0.9, 1.0)
            out.append(
                make(
                    "visualization_msgs/msg/Marker",
                    header=header(t_ns, "world"),
                    ns=f"fish{k}",
                    id=j,
                    type=1,
                    action=0,
                    pose=_pose(p, q),
                    scale=_vec(sizes[j]),
                    color=make(
                        "std_msgs/msg/ColorRGBA", r=color[0], g=color[1], b=color[2], a=color[3]
                    ),
                )
            )
    return serialize(make("visualization_msgs/msg/MarkerArray", markers=out))
