"""Bodies as data (fluid_sim_node/body.py): the built-in fish as a URDF, checked against the
numbers of its geometry worked out by hand and read back by an independent reader (MuJoCo's own
URDF loader); a URDF written here by hand read by both to the same chain; every body the
simulator cannot take refused in one line naming the element."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fluid_sim_node import SimConfig
from fluid_sim_node.body import BodyError, fish_urdf, parse_urdf

FLUIDFISH = str(Path(sys.prefix) / "bin" / "fluidfish")
ROOT = Path(__file__).resolve().parents[1]
LIMIT = math.radians(30.0)


@pytest.mark.parametrize("joints", [1, 2, 3, 5])
def test_the_built_in_fish_as_a_urdf_is_its_geometry(joints):
    """n + 1 boxes of 0.30 / (n + 1) x 0.10 x 0.01 m, each of water's density (0.3 x 0.1 x 0.01
    m^3 x 998.2 kg/m^3 = 0.29946 kg in all), hinges about y at +-30 degrees, 0.01 N m, 12 rad/s."""
    body = parse_urdf(fish_urdf(SimConfig(joints=joints)))
    assert [link.name for link in body.links] == [f"body{k}" for k in range(joints + 1)]
    assert body.joint_names == [f"joint{j}" for j in range(joints)]
    seg = 0.30 / (joints + 1)
    for link in body.links:
        np.testing.assert_allclose(link.size, (seg, 0.10, 0.01), rtol=1e-12)
        np.testing.assert_allclose(link.centre, (-seg / 2, 0, 0), rtol=1e-12)
    assert math.isclose(sum(body.masses(998.2)), 0.29946, rel_tol=1e-12)
    assert body.inertial_notes(998.2) == []  # the URDF's masses are the density's
    for k, j in enumerate(body.joints):
        assert (j.parent, j.child) == (f"body{k}", f"body{k + 1}")
        assert j.axis == (0.0, 1.0, 0.0)
        np.testing.assert_allclose(j.origin, (-seg, 0, 0), rtol=1e-12)
        assert math.isclose(j.lower, -LIMIT) and math.isclose(j.upper, LIMIT)
        assert (j.effort, j.velocity) == (0.01, 12.0)


def test_mujocos_own_urdf_loader_reads_the_built_in_fish_to_the_same_chain():
    import mujoco

    text = fish_urdf(SimConfig(joints=3, fluid_density=1.2))
    m = mujoco.MjModel.from_xml_string(text)
    body = parse_urdf(text)
    # MuJoCo welds the URDF's root to the world: body0 becomes part of it.
    assert [m.body(i).name for i in range(1, m.nbody)] == [link.name for link in body.links[1:]]
    assert [m.joint(i).name for i in range(m.njnt)] == body.joint_names
    assert list(m.jnt_type) == [mujoco.mjtJoint.mjJNT_HINGE] * 3
    np.testing.assert_allclose(m.jnt_axis, [j.axis for j in body.joints])
    np.testing.assert_allclose(m.jnt_range, [(j.lower, j.upper) for j in body.joints])
    np.testing.assert_allclose(m.body_parentid[1:], [0, 1, 2])
    # Each box 0.075 x 0.1 x 0.01 m (MuJoCo keeps half sizes), 7.5e-5 m^3 x 1.2 kg/m^3 each.
    np.testing.assert_allclose(m.geom_size, [[0.0375, 0.05, 0.005]] * 4, rtol=1e-12)
    np.testing.assert_allclose(m.body_mass[1:], [9e-5] * 3, rtol=1e-12)


TAPERED = """<?xml version="1.0"?>
<!-- A tapered fish, written by hand: three boxes narrowing to the tail. -->
<robot name="tapered">
  <link name="head">
    <collision>
      <origin xyz="-0.06 0 0"/><geometry><box size="0.12 0.12 0.01"/></geometry>
    </collision>
  </link>
  <link name="middle">
    <visual><geometry><mesh filename="package://fish/middle.dae"/></geometry></visual>
    <collision>
      <origin xyz="-0.05 0 0"/><geometry><box size="0.1 0.09 0.01"/></geometry>
    </collision>
    <inertial>
      <mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <link name="tail">
    <collision>
      <origin xyz="-0.04 0 0"/><geometry><box size="0.08 0.06 0.01"/></geometry>
    </collision>
  </link>
  <joint name="neck" type="revolute">
    <parent link="head"/><child link="middle"/><origin xyz="-0.12 0 0"/>
    <axis xyz="0 2 0"/><limit lower="-0.4" upper="0.4" effort="0.02" velocity="10"/>
  </joint>
  <joint name="waist" type="revolute">
    <parent link="middle"/><child link="tail"/><origin xyz="-0.1 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-0.5" upper="0.5" effort="0.01" velocity="12"/>
  </joint>
</robot>
"""


def test_a_hand_written_tapered_fish_reads_alike_in_both_readers():
    import mujoco

    body = parse_urdf(TAPERED)
    assert [link.name for link in body.links] == ["head", "middle", "tail"]
    assert [link.size for link in body.links] == [
        (0.12, 0.12, 0.01),
        (0.1, 0.09, 0.01),
        (0.08, 0.06, 0.01),
    ]
    assert body.joints[0].axis == (0.0, 1.0, 0.0)  # normalised
    assert [(j.lower, j.upper, j.effort, j.velocity) for j in body.joints] == [
        (-0.4, 0.4, 0.02, 10.0),
        (-0.5, 0.5, 0.01, 12.0),
    ]
    # The middle's stated 0.05 kg is not water's 0.1 x 0.09 x 0.01 x 998.2 = 0.0898380 kg.
    (note,) = body.inertial_notes(998.2)
    assert note.startswith("link middle: its <inertial> mass 0.05 kg is not the body density's")
    m = mujoco.MjModel.from_xml_string(TAPERED)
    assert [m.joint(i).name for i in range(m.njnt)] == ["neck", "waist"]
    np.testing.assert_allclose(m.jnt_range, [(-0.4, 0.4), (-0.5, 0.5)])
    np.testing.assert_allclose(m.jnt_axis, [(0, 1, 0), (0, 1, 0)])
    np.testing.assert_allclose(
        sorted(map(tuple, 2 * m.geom_size)), sorted(link.size for link in body.links)
    )


def _with(old: str, new: str) -> str:
    assert old in TAPERED
    return TAPERED.replace(old, new, 1)


BAD = [
    (
        _with('name="neck" type="revolute"', 'name="neck" type="prismatic"'),
        "joint neck: type 'prismatic'",
    ),
    (
        _with('name="waist" type="revolute"', 'name="waist" type="continuous"'),
        "joint waist: type 'continuous'",
    ),
    (
        _with(
            '<parent link="middle"/><child link="tail"/>',
            '<parent link="head"/><child link="tail"/>',
        ),
        "link head: two joints leave it (neck, waist); the body must be one chain",
    ),
    (
        _with('<box size="0.08 0.06 0.01"/>', '<cylinder radius="0.03" length="0.08"/>'),
        "link tail: a cylinder geometry",
    ),
    (
        _with('<box size="0.08 0.06 0.01"/>', '<mesh filename="tail.stl"/>'),
        "link tail: a mesh geometry",
    ),
    (_with('<box size="0.08 0.06 0.01"/>', "<box/>"), "link tail <box size> is missing"),
    (
        _with('<box size="0.08 0.06 0.01"/>', '<box size="0.08 0 0.01"/>'),
        "link tail: box size '0.08 0 0.01' is not positive",
    ),
    (
        _with('lower="-0.5" upper="0.5"', 'lower="-1.2" upper="1.2"'),
        "joint waist: limits [-1.2, 1.2] rad go beyond the servo's reach",
    ),
    (_with("</robot>", ""), "not a URDF: the XML does not parse"),
    (
        _with(
            '<collision>\n      <origin xyz="-0.04 0 0"/><geometry><box size="0.08 0.06 0.01"/>'
            "</geometry>\n    </collision>",
            '<visual><geometry><box size="0.08 0.06 0.01"/></geometry></visual>',
        ),
        "link tail: 0 <collision> elements; one box is needed",
    ),
    (
        _with(
            '<parent link="middle"/><child link="tail"/>',
            '<parent link="middle"/><child link="fin"/>',
        ),
        "joint waist: no link named 'fin'",
    ),
    (
        _with("<robot", "<robotx").replace("</robot>", "</robotx>"),
        "not a URDF: the root element is <robotx>",
    ),
]


@pytest.mark.parametrize("text, words", BAD)
def test_a_body_the_simulator_cannot_take_is_refused_in_one_line(text, words):
    with pytest.raises(BodyError) as err:
        parse_urdf(text)
    assert str(err.value).startswith(words) and "\n" not in str(err.value), str(err.value)


def test_two_chains_are_refused():
    two = TAPERED.replace(
        """  <joint name="waist" type="revolute">
    <parent link="middle"/><child link="tail"/><origin xyz="-0.1 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-0.5" upper="0.5" effort="0.01" velocity="12"/>
  </joint>
""",
        "",
    )
    with pytest.raises(BodyError, match=r"the links form 2 chains \(roots head, tail\)"):
        parse_urdf(two)


def test_the_cli_prints_the_fish_and_checks_a_file_in_one_line(tmp_path):
    urdf = subprocess.run(
        [FLUIDFISH, "body", "urdf", "--joints", "5"], capture_output=True, text=True, timeout=60
    )
    assert urdf.returncode == 0 and parse_urdf(urdf.stdout).joint_names == [
        f"joint{j}" for j in range(5)
    ]
    bad = tmp_path / "bad.urdf"
    bad.write_text(BAD[3][0])
    p = subprocess.run(
        [FLUIDFISH, "body", "check", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 2 and p.stderr.strip().splitlines() == [
        f"fluidfish body: error: {bad}: link tail: a cylinder geometry; the fluid model takes "
        "boxes only"
    ]
    good = tmp_path / "tapered.urdf"
    good.write_text(TAPERED)
    p = subprocess.run(
        [FLUIDFISH, "body", "check", str(good)], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 0, p.stderr
    assert "body tapered, 3 box links, 2 hinges" in p.stdout
    assert (
        "joint neck: head -> middle, axis 0 1 0, [-0.4, 0.4] rad, 0.02 N m, 10 rad/s" in p.stdout
    )
    assert "note: link middle: its <inertial> mass 0.05 kg" in p.stdout


@pytest.mark.ros
def test_the_simulator_publishes_its_fish_on_robot_description(procs, ros):
    """A real subscriber with robot_state_publisher's QoS, joined after the simulator started,
    gets the URDF of the fish it simulates; a reconfiguration to 3 joints sends the new body."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from tests.rosutil import call, namespace, wait_for

    ns = namespace()
    procs.start("fluid_sim_node", "-r", f"__ns:={ns}", name="sim")
    wait_for(lambda: ("fluid_sim", ns) in ros.get_node_names_and_namespaces(), 60, "the simulator")
    got: list = []
    qos = QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    ros.create_subscription(String, f"{ns}/robot_description", got.append, qos)
    wait_for(lambda: len(got) >= 1, 60, "the latched robot_description")
    assert parse_urdf(got[-1].data) == parse_urdf(fish_urdf(SimConfig()))
    client = ros.create_client(SetParameters, f"{ns}/fluid_sim/set_parameters")
    three = Parameter(
        name="joints",
        value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=3),
    )
    assert call(client, SetParameters.Request(parameters=[three])).results[0].successful
    wait_for(lambda: len(got) >= 2, 60, "the new body")
    assert parse_urdf(got[-1].data).joint_names == ["joint0", "joint1", "joint2"]
    ros.destroy_client(client)
    # Its robot_description parameter, as robot_state_publisher's: the URDF's text (with the
    # joints it counts, set together); the body it publishes is then that text itself. A body
    # it cannot take is refused in one line, the old kept.
    from rcl_interfaces.srv import SetParametersAtomically

    atomic = ros.create_client(
        SetParametersAtomically, f"{ns}/fluid_sim/set_parameters_atomically"
    )
    tapered = (ROOT / "bodies" / "tapered_fish.urdf").read_text()

    def body(text: str, joints: int):
        return [
            Parameter(
                name="robot_description",
                value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=text),
            ),
            Parameter(
                name="joints",
                value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=joints),
            ),
        ]

    bad = call(atomic, SetParametersAtomically.Request(parameters=body(BAD[3][0], 2))).result
    assert not bad.successful and "link tail: a cylinder geometry" in bad.reason
    assert "\n" not in bad.reason
    ok = call(atomic, SetParametersAtomically.Request(parameters=body(tapered, 2))).result
    assert ok.successful, ok.reason
    wait_for(lambda: len(got) >= 3, 60, "the URDF body")
    assert got[-1].data == tapered
    ros.destroy_client(atomic)


@pytest.mark.ros
@pytest.mark.parametrize("engine", ["pybullet", "mujoco"])
def test_a_tapered_fish_evolves_to_swim_through_ros_and_its_bag_holds_it(tmp_path, engine):
    """`fluidfish evolve --body bodies/tapered_fish.urdf` through the three nodes: a short
    evolution finds a fish that swims forward; the run records the body (config.json), the bag
    holds its URDF on /robot_description and names its joints in the best fish's joint states
    (read by rosbags, not the project's reader); the best genome re-run in-process in the run's
    body (`fluidfish episode`, which takes it from config.json) scores the fitness the run
    recorded, bit for bit."""
    from rosbags.highlevel import AnyReader

    tapered = ROOT / "bodies" / "tapered_fish.urdf"
    out = tmp_path / "run"
    p = subprocess.run(
        [FLUIDFISH, "evolve", "--body", str(tapered), "--engine", engine, "--generations", "4",
         "--population", "12", "--out", str(out), "--bag", str(out / "bag")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    config = json.loads((out / "config.json").read_text())
    assert config["robot_description"] == tapered.read_text() and config["joints"] == 2
    rows = (out / "generations.csv").read_text().splitlines()
    header, last = rows[0].split(","), rows[-1].split(",")
    best = float(last[header.index("best_fitness_so_far")])
    with AnyReader([out / "bag"]) as r:
        desc = [c for c in r.connections if c.topic == "/robot_description"]
        (text,) = [r.deserialize(raw, c.msgtype).data for c, _, raw in r.messages(desc)]
        states = [c for c in r.connections if c.topic == "/best/joint_states"]
        c, _, raw = next(r.messages(states))
        names = list(r.deserialize(raw, c.msgtype).name)
    assert text == tapered.read_text()
    assert names[:2] == ["fish0/head_to_trunk", "fish0/trunk_to_tail"]
    again = subprocess.run(
        [FLUIDFISH, "episode", "--genome", str(out / "best_genome.json")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert "robot_description (the URDF of body tapered_fish)" in again.stderr
    episode = json.loads(again.stdout)
    assert episode["fitness"] == best
    assert episode["distance"] > 0.02  # forward, centimetres in 5 s
