"""The lockstep's CDR codec (fluidfish.cdr) against rosbags' independent serializer: the bytes
the simulator and the controller publish are exactly what a typed ROS message serializes to, and
the readers take any well-formed message of the type (other frames, other names, names that
change) and refuse malformed bytes with a CDRError."""

from __future__ import annotations

import numpy as np
import pytest

from fluid_sim_node import streams
from fluidfish import cdr


def _ns(sec, nanosec):
    return sec * 1_000_000_000 + nanosec


# The references, serialized by rosbags (streams.make / serialize are rosbags' types; the streams
# of the lockstep themselves are now written by fluidfish.cdr, the code under test).
def _rb_state(t_ns, names, theta, omega):
    return streams.serialize(
        streams.make(
            "sensor_msgs/msg/JointState",
            header=streams.header(t_ns, "world"),
            name=list(names),
            position=np.asarray(theta, float).ravel(),
            velocity=np.asarray(omega, float).ravel(),
        )
    )


def _rb_command(t_ns, episode, step, targets, sender=0):
    N, n = targets.shape
    return streams.serialize(
        streams.make(
            "msgs_spec/msg/JointCommands",
            header=streams.header(t_ns, "world"),
            episode=episode,
            step=step,
            fish=N,
            joints=n,
            sender=sender,
            targets=np.asarray(targets, float).ravel(),
        )
    )


def _rb_clock(t_ns):
    return streams.serialize(streams.make("rosgraph_msgs/msg/Clock", clock=streams.stamp(t_ns)))


@pytest.mark.parametrize("fish,joints", [(1, 1), (30, 2), (7, 5), (0, 2)])
def test_joint_state_writer_equals_rosbags_bytes(fish, joints):
    rng = np.random.default_rng(fish * 10 + joints)
    names = streams.joint_names(fish, joints)
    theta, omega = rng.normal(size=fish * joints), rng.normal(size=fish * joints)
    writer = cdr.JointStateWriter(names)
    for sec, nanosec in ((0, 0), (12, 999_999_999), (2**31 - 1, 5)):
        assert writer.pack(sec, nanosec, theta, omega) == _rb_state(
            _ns(sec, nanosec), names, theta, omega
        )


@pytest.mark.parametrize("fish,joints", [(1, 1), (30, 2), (7, 5)])
def test_joint_commands_writer_equals_rosbags_bytes(fish, joints):
    targets = np.random.default_rng(3).normal(size=(fish, joints))
    for sender in (0, 1, 2**64 - 1):
        writer = cdr.JointCommandsWriter(41, fish, joints, sender=sender)
        for step in (0, 1, 299, 2**32 - 1):
            assert writer.pack(3, 250, step, targets) == _rb_command(
                _ns(3, 250), 41, step, targets, sender
            )


def test_clock_equals_rosbags_bytes():
    assert cdr.clock(7, 123) == _rb_clock(_ns(7, 123))


def test_joint_state_reader_reads_what_rosbags_wrote_with_any_names_and_frame():
    reader = cdr.JointStateReader()
    rng = np.random.default_rng(5)
    shapes = [(30, 2), (30, 2), (4, 3), (30, 2)]  # the names change, then change back
    for k, (fish, joints) in enumerate(shapes):
        theta, omega = rng.normal(size=fish * joints), rng.normal(size=fish * joints)
        store = streams.typestore()
        msg = streams.make(
            "sensor_msgs/msg/JointState",
            header=streams.make(
                "std_msgs/msg/Header", stamp=streams.stamp(_ns(k, 7)), frame_id="w" * k
            ),
            name=[f"a{'x' * (i % 3)}" for i in range(fish * joints)]
            if k == 2
            else streams.joint_names(fish, joints),
            position=theta,
            velocity=omega,
        )
        data = bytes(store.serialize_cdr(msg, msg.__msgtype__))
        stamp, pos, vel = reader.read(data)
        assert stamp == (k, 7)
        assert np.array_equal(pos, theta) and np.array_equal(vel, omega)


def test_joint_state_reader_takes_unequal_lengths_and_reports_them():
    msg = streams.make(
        "sensor_msgs/msg/JointState",
        name=["a", "b"],
        position=np.array([1.0, 2.0]),
        velocity=np.array([], dtype=np.float64),
    )
    stamp, pos, vel = cdr.JointStateReader().read(
        bytes(streams.typestore().serialize_cdr(msg, msg.__msgtype__))
    )
    assert pos.tolist() == [1.0, 2.0] and vel.size == 0


def test_read_joint_commands_reads_what_rosbags_wrote():
    targets = np.arange(6.0).reshape(3, 2)
    data = _rb_command(_ns(9, 10), 4, 17, targets, sender=0xFEEDFACE12345678)
    stamp, episode, step, fish, joints, values, sender = cdr.read_joint_commands(data)
    assert (stamp, episode, step, fish, joints) == ((9, 10), 4, 17, 3, 2)
    assert sender == 0xFEEDFACE12345678
    assert values.tolist() == targets.ravel().tolist()


def test_malformed_bytes_are_refused():
    good_state = _rb_state(5, streams.joint_names(2, 2), np.zeros(4), np.zeros(4))
    good_command = _rb_command(5, 1, 2, np.zeros((2, 2)))
    for bad in (good_state[:-9], good_state[:10], b"\x00\x00\x00\x00" + good_state[4:], b""):
        with pytest.raises(cdr.CDRError):
            cdr.JointStateReader().read(bad)
    for bad in (good_command[:-1], good_command[:20], b"\x00\x00\x00\x00" + good_command[4:]):
        with pytest.raises(cdr.CDRError):
            cdr.read_joint_commands(bad)


def test_writers_refuse_arrays_of_the_wrong_size():
    with pytest.raises(ValueError):
        cdr.JointStateWriter(["a", "b"]).pack(0, 0, np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError):
        cdr.JointCommandsWriter(0, 2, 2).pack(0, 0, 0, np.zeros(3))


def test_rclpy_reads_the_written_bytes_and_the_readers_read_rclpys():
    """rclpy's own serializer (fastcdr) as the second reference. Its bytes are not equal to
    rosbags' (it leaves padding bytes uninitialised and the buffer longer than the message), so
    the check is both ways through the types: rclpy deserialises what the writers publish, and
    the readers take what a typed rclpy publisher sends."""
    import array

    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    from msgs_spec.msg import JointCommands

    names = streams.joint_names(30, 2)
    theta, omega = np.linspace(-1, 1, 60), np.linspace(2, 3, 60)
    m = deserialize_message(cdr.JointStateWriter(names).pack(4, 5, theta, omega), JointState)
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (4, 5, "world")
    assert (
        list(m.name) == names
        and list(m.position) == theta.tolist()
        and list(m.velocity) == omega.tolist()
    )
    c = deserialize_message(
        cdr.JointCommandsWriter(6, 30, 2, sender=2**63 + 9).pack(4, 5, 7, theta), JointCommands
    )
    assert (c.episode, c.step, c.fish, c.joints, list(c.targets)) == (6, 7, 30, 2, theta.tolist())
    assert c.sender == 2**63 + 9

    typed = JointState(name=names)
    typed.header.frame_id, typed.header.stamp.sec, typed.header.stamp.nanosec = "base", 8, 9
    typed.position, typed.velocity = (
        array.array("d", theta.tobytes()),
        array.array("d", omega.tobytes()),
    )
    stamp, pos, vel = cdr.JointStateReader().read(serialize_message(typed))
    assert stamp == (8, 9) and pos.tolist() == theta.tolist() and vel.tolist() == omega.tolist()
    typed = JointCommands(episode=3, step=2, fish=30, joints=2, sender=77)
    typed.header.stamp.sec, typed.targets = 1, array.array("d", theta.tobytes())
    read = cdr.read_joint_commands(serialize_message(typed))
    assert read[:5] == ((1, 0), 3, 2, 30, 2) and read[6] == 77


def test_the_recorder_writes_the_live_bytes():
    """streams (what the bag writer records) builds the lockstep's streams with the same writers
    the nodes publish with: equal to rosbags' bytes too."""
    names = streams.joint_names(3, 2)
    theta, omega, targets = np.arange(6.0), -np.arange(6.0), np.ones((3, 2))
    assert streams.joint_state(_ns(2, 3), names, theta, omega) == _rb_state(
        _ns(2, 3), names, theta, omega
    )
    assert streams.joint_command(_ns(2, 3), 5, 9, targets) == _rb_command(_ns(2, 3), 5, 9, targets)
    assert streams.clock(_ns(2, 3)) == _rb_clock(_ns(2, 3))


def test_every_marker_the_delete_all_too_is_in_the_world_frame():
    """RViz drops (and warns about) a marker with an empty frame_id: the first markers of an
    episode, a DELETEALL then one CUBE per body, all carry `world`, read back by rclpy."""
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    pos, quat = np.zeros((2, 3, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (2, 3, 1))
    msg = deserialize_message(
        streams.markers(7, pos, quat, (0.1, 0.05, 0.01), clear=True), MarkerArray
    )
    assert [m.action for m in msg.markers] == [Marker.DELETEALL] + [Marker.ADD] * 6
    assert {m.header.frame_id for m in msg.markers} == {"world"}
