"""Bags of real runs, read back by independent readers (rosbags, mcap); replay; analysis."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader

from evolution_node.node import STATS_QOS
from msgs_spec.msg import GenerationStats
from tests.rosutil import log_of, namespace, start_pair, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]
BIN = Path(sys.prefix) / "bin"
DEEP = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
#: robot_description as RViz's RobotModel subscribes to it: reliable, transient local, the last.
DESCRIPTION = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
STEPS, POP, GENS = 60, 6, 3


def run_meta(bag: Path) -> dict:
    """The run metadata as `ros2 bag info` users find it: metadata.yaml's custom_data."""
    import yaml

    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return json.loads(info["custom_data"]["fluidfish.run"])


def import_type(typename):
    import importlib

    pkg, kind, name = typename.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


TOPICS = {
    "/generation_stats": "msgs_spec/msg/GenerationStats",
    "/best_genome": "msgs_spec/msg/Genome",
    "/best/joint_states": "sensor_msgs/msg/JointState",
    "/best/joint_commands": "msgs_spec/msg/JointCommands",
    "/best/fish_poses": "geometry_msgs/msg/PoseArray",
    "/best/fluid_forces": "msgs_spec/msg/FluidForces",
    "/best/markers": "visualization_msgs/msg/MarkerArray",
}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, ros_session):
    """One real run through the three nodes, recorded; the test process counts what it
    published."""
    ros = ros_session
    from tests.rosutil import Procs

    tmp = tmp_path_factory.mktemp("rec")
    procs = Procs(tmp)
    ns = namespace()
    counts = {t: 0 for t in TOPICS}
    subs = []
    for topic, typename in TOPICS.items():
        qos = STATS_QOS if topic in ("/generation_stats", "/best_genome") else DEEP

        def cb(_, topic=topic):
            counts[topic] += 1

        subs.append(ros.create_subscription(import_type(typename), ns + topic, cb, qos))
    described = []  # the simulator's robot_description, as a late-joining RViz would get it
    from std_msgs.msg import String

    subs.append(
        ros.create_subscription(String, ns + "/robot_description", described.append, DESCRIPTION)
    )
    try:
        start_pair(procs, ns)
        bag = tmp / "bag"
        evo = procs.start(
            "evolution_node",
            "-r",
            f"__ns:={ns}",
            "-p",
            f"generations:={GENS}",
            "-p",
            f"population:={POP}",
            "-p",
            f"steps:={STEPS}",
            "-p",
            f"bag:={bag}",
            "-p",
            "wait_for_watchers:=1",
            "-p",
            "seed:=4",
            name="evo",
        )
        assert evo.wait(120) == 0, log_of(evo)
        wait_for(lambda: counts["/best/markers"] >= GENS * (STEPS + 1), 10, "the recorded streams")
        time.sleep(0.5)
        assert not ros.callback_errors, f"a callback raised: {ros.callback_errors[0]!r}"
        counts["live_description"] = [m.data for m in described]
        yield bag, dict(counts), ns
    finally:
        procs.stop()


def test_bag_opens_with_rosbags_and_counts_match_what_was_published(recorded):
    bag, counts, ns = recorded
    with Reader(bag) as r:
        got = {c.topic: c.msgcount for c in r.connections}
        n = sum(1 for _ in r.messages())
    meta = run_meta(bag)
    # The run published its topics under its namespace; the bag keeps the graph-independent names.
    for topic, published in counts.items():
        if topic in TOPICS:
            assert got[topic] == published, topic
    # Every state of an episode, the final one too: as long as the poses (commands: one less).
    assert got["/generation_stats"] == GENS and got["/best/joint_states"] == GENS * (STEPS + 1)
    assert got["/clock"] == got["/best/fish_poses"] == GENS * (STEPS + 1)
    assert got["/best/joint_commands"] == GENS * STEPS
    assert n == sum(got.values())
    assert meta["seed"] == 4 and meta["parameters"]["evolution"]["population"] == POP
    assert meta["parameters"]["fluid_sim"]["max_torque"] == 0.01 and "command_line" in meta
    assert meta["versions"]["pybullet"] == "3.2.7"


def test_bag_decodes_with_its_own_definitions_and_the_mcap_reader(recorded):
    bag, _, _ = recorded
    with AnyReader([bag]) as r:  # no typestore given: only the definitions in the bag
        decoded = 0
        for conn, _, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            decoded += 1
            if conn.topic == "/generation_stats":
                assert len(msg.best_genome.values) == 37
        assert decoded == sum(c.msgcount for c in r.connections)
    from mcap.reader import make_reader

    files = sorted(bag.glob("*.mcap"))
    assert len(files) == GENS
    total = 0
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            schemas = {s.name for s in reader.get_summary().schemas.values()}
            assert "msgs_spec/msg/GenerationStats" in schemas
            total += sum(1 for _ in reader.iter_messages())
    assert total == decoded


def test_resimulate_reproduces_the_recorded_trajectories(recorded):
    bag, _, _ = recorded
    p = subprocess.run(
        [str(BIN / "fluidfish"), "replay", str(bag), "--resimulate"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    result = json.loads(p.stdout.strip().splitlines()[-1])
    assert result["episodes"] == GENS and result["max_deviation"] <= 1e-9


def test_never_overwrite_a_bag(recorded, procs):
    bag, _, _ = recorded
    before = sorted(os.listdir(bag))
    evo = procs.start("evolution_node", "-p", f"bag:={bag}", name="evo2")
    assert evo.wait(30) == 2 and "already exists" in log_of(evo)
    p = subprocess.run(
        [str(BIN / "fluidfish"), "evolve", "--generations", "1", "--bag", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "already exists" in p.stderr
    assert sorted(os.listdir(bag)) == before


def test_replay_publishes_everything_in_order_with_scaled_spacing(recorded, ros):
    bag, _, _ = recorded
    rate = 4.0
    received = []
    topic = "/best/joint_states"
    ros.create_subscription(
        import_type(TOPICS[topic]), topic, lambda m: received.append((time.monotonic(), m)), DEEP
    )
    started = time.monotonic()
    p = subprocess.run(
        [
            str(BIN / "fluidfish"),
            "replay",
            str(bag),
            "--rate",
            str(rate),
            "--topics",
            topic,
            "--wait-subscribers",
            "20",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    took = time.monotonic() - started
    wait_for(
        lambda: len(received) == GENS * (STEPS + 1),
        10,
        "every replayed message",
        lambda: f"got {len(received)}",
    )
    with Reader(bag) as r:
        recorded_t = [t for c, t, _ in r.messages() if c.topic == topic]
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in received]
    assert stamps == sorted(recorded_t)  # all, in recorded order
    arrival = np.array([t for t, _ in received]) - received[0][0]
    expected = (np.array(stamps) - stamps[0]) / 1e9 / rate
    # The replay keeps an absolute schedule (it sleeps until each message is due), so it cannot
    # end before the recorded span / rate: a replay ignoring the rate (all at once: ~0.01 x)
    # fails that, whatever the machine's load. Arrival times are the receiving thread's, which a
    # loaded 2-core machine can stall (seen: 0.6 s, then a catch-up burst; a late first arrival
    # shortened the span to 0.86 x once), so they only bound it from above, far from the rate
    # misapplied (x rate^2 = 16 x, or 1 / rate).
    assert took >= expected[-1], (took, expected[-1])
    span = arrival[-1] / expected[-1]
    assert span < 2.5, span
    assert expected[-1] > 1.0


def test_sigkill_leaves_a_bag_with_every_finished_generation(procs, ros, tmp_path):
    ns = namespace()
    start_pair(procs, ns)
    got = []
    ros.create_subscription(GenerationStats, f"{ns}/generation_stats", got.append, STATS_QOS)
    bag = tmp_path / "killed"
    evo = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=1000",
        "-p",
        f"population:={POP}",
        "-p",
        "steps:=120",
        "-p",
        f"bag:={bag}",
        name="evo",
    )
    wait_for(lambda: len(got) >= 3, 60, "three generations")
    os.killpg(evo.pid, signal.SIGKILL)
    evo.wait(10)
    finished = {m.generation for m in got}
    with Reader(bag) as r:
        gens = [m for c, _, raw in r.messages() if c.topic == "/generation_stats" for m in [raw]]
        count = {c.topic: c.msgcount for c in r.connections}["/generation_stats"]
    assert count == len(gens) >= len(finished) >= 3
    from fluidfish_lab.bags.reader import read_bag

    run = read_bag(bag)
    in_bag = [m.generation for m in run.stats()]
    assert in_bag == list(range(len(in_bag))) and finished <= set(in_bag)
    from mcap.reader import make_reader

    for f in sorted(bag.glob("*.mcap")):  # every listed file is complete
        with open(f, "rb") as fh:
            assert make_reader(fh).get_summary() is not None


def test_sqlite3_storage_on_request(procs, tmp_path):
    ns = namespace()
    start_pair(procs, ns)
    bag = tmp_path / "sq"
    evo = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=2",
        "-p",
        "population:=4",
        "-p",
        "steps:=30",
        "-p",
        f"bag:={bag}",
        "-p",
        "bag_storage:=sqlite3",
        name="evo",
    )
    assert evo.wait(120) == 0, log_of(evo)
    assert len(list(bag.glob("*.db3"))) == 2
    with Reader(bag) as r:
        assert {c.topic: c.msgcount for c in r.connections}["/best/joint_states"] == 62


def test_analyze_plots_the_bags_data(recorded, tmp_path):
    bag, _, _ = recorded
    out = tmp_path / "fig"
    p = subprocess.run(
        [str(BIN / "fluidfish"), "analyze", str(bag), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    for name in (
        "fig09_position.png",
        "fig10_15_joint_angles.png",
        "fig16_bend_unbend.png",
        "fig18_20_fitness.png",
        "summary.md",
        "summary.csv",
        "bag_best.gif",
    ):
        assert (out / name).stat().st_size > 1000 or name.endswith((".md", ".csv")), name
    # One bag is one joint count: its number is in the table, but there is no topology to draw.
    assert not (out / "fig23_topology.png").exists()
    # Independent read of the bag (rosbags AnyReader, the bag's own definitions).
    stats, js, poses = [], [], []
    with AnyReader([bag]) as r:
        for c, t, raw in r.messages():
            m = r.deserialize(raw, c.msgtype)
            if c.topic == "/generation_stats":
                stats.append(m)
            elif c.topic == "/best/joint_states":
                js.append((t, m))
            elif c.topic == "/best/fish_poses":
                poses.append((t, m))
    rows = list(csv.DictReader(open(out / "fig18_20_fitness.csv")))
    assert [float(r["best_fitness"]) for r in rows] == [m.best_fitness for m in stats]
    assert [float(r["mean_fitness"]) for r in rows] == [m.mean_fitness for m in stats]
    # The plotted episode is the generation with the highest best fitness.
    window = run_meta(bag)["window_ns"]
    gen = int(np.argmax([m.best_fitness for m in stats]))
    ep_js = [m for t, m in js if t // window == gen]
    ep_poses = [m for t, m in poses if t // window == gen]
    theta = np.array([list(m.position) for m in ep_js])
    omega = np.array([list(m.velocity) for m in ep_js])
    com_x = np.array([np.mean([p.position.x for p in m.poses]) for m in ep_poses])
    rows = list(csv.DictReader(open(out / "fig09_position.csv")))
    np.testing.assert_array_equal([float(r["x"]) for r in rows], com_x - com_x[0])
    rows = list(csv.DictReader(open(out / "fig10_15_joint_angles.csv")))
    np.testing.assert_allclose(
        [float(r["theta_deg"]) for r in rows if r["joint"] == "joint2_tail"],
        np.degrees(theta[:, 1]),
        rtol=0,
        atol=1e-12,
    )

    def mean_speed(moving: np.ndarray) -> float:  # a joint that never bends (or unbends): NaN
        return float(np.abs(moving).mean()) if moving.size else math.nan

    bend = [mean_speed(omega[theta[:, i] * omega[:, i] > 0, i]) for i in range(2)]
    unbend = [mean_speed(omega[theta[:, i] * omega[:, i] < 0, i]) for i in range(2)]
    rows = list(csv.DictReader(open(out / "fig16_bend_unbend.csv")))
    np.testing.assert_allclose([float(r["bend_speed"]) for r in rows], bend, rtol=1e-12)
    np.testing.assert_allclose([float(r["unbend_speed"]) for r in rows], unbend, rtol=1e-12)
    # The amplitude, as `fluidfish episode` and the experiments define it: half the peak-to-peak
    # range of the episode's second half, in degrees (not the standard deviation).
    half = theta[theta.shape[0] // 2 :]
    rows = list(csv.DictReader(open(out / "summary.csv")))
    np.testing.assert_allclose(
        [float(v) for v in rows[0]["amplitude_deg"].split()],
        np.degrees(0.5 * (half.max(axis=0) - half.min(axis=0))),
        rtol=1e-12,
    )
    assert "amplitude per joint [deg, half peak-to-peak]" in (out / "summary.md").read_text()
    rows = list(csv.DictReader(open(out / "fig23_topology.csv")))
    assert rows[0]["joints"] == "2" and float(rows[0]["mean_distance"]) == pytest.approx(
        com_x[-1] - com_x[0]
    )


def test_analyze_errors_and_a_truncated_bag(recorded, tmp_path):
    bag, _, _ = recorded
    fl = str(BIN / "fluidfish")
    p = subprocess.run(
        [fl, "analyze", str(tmp_path / "none"), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert (
        p.returncode == 2
        and "does not exist" in p.stderr
        and len(p.stderr.strip().splitlines()) == 1
    )
    # A rosbag2 bag of another kind (written by rosbags, no Fluid Fish metadata).
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    other = tmp_path / "other"
    with Writer(other, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        w.write(
            c,
            1,
            ts.serialize_cdr(ts.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"),
        )
    p = subprocess.run(
        [fl, "analyze", str(other), "--out", str(tmp_path / "o")], capture_output=True, text=True
    )
    assert p.returncode == 2 and "not one recorded by a Fluid Fish run" in p.stderr
    # Truncate the last storage file: the rest is used, and the damage is named.
    import shutil

    cut = tmp_path / "cut"
    shutil.copytree(bag, cut)
    last = sorted(cut.glob("*.mcap"))[-1]
    data = last.read_bytes()
    last.write_bytes(data[: len(data) // 2])
    p = subprocess.run(
        [fl, "analyze", str(cut), "--out", str(tmp_path / "o2"), "--no-gif"],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    assert last.name in p.stderr and "damaged" in p.stderr
    rows = list(csv.DictReader(open(tmp_path / "o2" / "fig18_20_fitness.csv")))
    assert [int(r["generation"]) for r in rows] == list(range(GENS - 1))


def test_bags_carry_the_offered_qos_and_replay_honours_it(recorded, ros):
    bag, _, _ = recorded
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
        for t in meta["topics_with_message_count"]
    }
    # As rosbag2 writes them (a list of profiles with its keys), for every topic.
    assert set(qos) == set(TOPICS) | {"/clock", "/robot_description"}
    assert all(len(v) == 1 for v in qos.values())
    body = qos["/robot_description"][0]  # robot_state_publisher's QoS, the simulator's
    assert (body["durability"], body["depth"]) == ("transient_local", 1)
    stats = qos["/generation_stats"][0]
    assert (stats["reliability"], stats["durability"], stats["history"], stats["depth"]) == (
        "reliable",
        "transient_local",
        "keep_last",
        1000,
    )
    assert qos["/best/joint_states"][0]["durability"] == "volatile"
    from mcap.reader import make_reader

    with open(sorted(bag.glob("*.mcap"))[0], "rb") as fh:
        channels = {c.topic: c.metadata for c in make_reader(fh).get_summary().channels.values()}
    assert (
        "transient_local"
        in yaml.safe_load(channels["/generation_stats"]["offered_qos_profiles"])[0]["durability"]
    )
    # docs/ros.md's transient-local subscriber gets every replayed generation.
    got = []
    ros.create_subscription(
        import_type(TOPICS["/generation_stats"]), "/generation_stats", got.append, STATS_QOS
    )
    p = subprocess.run(
        [
            str(BIN / "fluidfish"),
            "replay",
            str(bag),
            "--rate",
            "50",
            "--topics",
            "/generation_stats",
            "--wait-subscribers",
            "20",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    wait_for(lambda: len(got) == GENS, 10, "every replayed generation", lambda: f"got {len(got)}")


def test_analyze_reads_one_storage_file_of_a_bag(recorded, tmp_path):
    bag, _, _ = recorded
    one = sorted(bag.glob("*.mcap"))[1]  # generation 1 alone
    p = subprocess.run(
        [str(BIN / "fluidfish"), "analyze", str(one), "--out", str(tmp_path / "f"), "--no-gif"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    assert "GIFs" not in p.stdout
    rows = list(csv.DictReader(open(tmp_path / "f" / "fig18_20_fitness.csv")))
    assert [int(float(r["generation"])) for r in rows] == [1]
    lone = tmp_path / "lone.mcap"
    lone.write_bytes(one.read_bytes())
    p = subprocess.run(
        [str(BIN / "fluidfish"), "analyze", str(lone), "--out", str(tmp_path / "g")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2 and "without its bag's metadata.yaml" in p.stderr


def test_joint_states_are_in_the_world_frame_and_stamped_on_the_step(recorded):
    bag, _, _ = recorded
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == "/best/joint_states"]
        msgs = [(t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages(connections=conns)]
    assert {m.header.frame_id for _, m in msgs} == {"world"}
    window = round((STEPS + 60) / 60 * 1e9)
    for k, (t, m) in enumerate(msgs[: STEPS + 1]):  # generation 0: step k at k dt, 0..STEPS
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t == round(k / 60 * 1e9)
    assert msgs[STEPS + 1][0] == window  # generation 1 starts its window


def _tiny_disk(path: Path, size: str) -> bool:
    """Mount a tmpfs of `size` on path (needs root); False where it cannot be done."""
    path.mkdir()
    return (
        os.geteuid() == 0
        and subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True
        ).returncode
        == 0
    )


def test_a_full_disk_ends_the_recording_in_one_line_and_keeps_every_finished_generation(tmp_path):
    from controller_node import GenomeLayout
    from evolution_node.loop import Evaluation, Generation, GenerationRecord
    from evolution_node.recorder import BagError, BagRecorder
    from evolution_node.results import ResultsError, ResultsWriter
    from fluid_sim_node import SimConfig, streams

    disk = tmp_path / "disk"
    if not _tiny_disk(disk, "400k"):
        pytest.skip("a full disk is simulated with a small tmpfs, which needs root (mount)")
    res = None
    try:
        rec = BagRecorder(disk / "bag", sim=SimConfig(batch_size=1), steps=30, run_metadata={})
        res = ResultsWriter(disk / "run", 2, {"seed": 1})
        low, high = GenomeLayout(2).init_bounds()
        genome = np.random.default_rng(0).uniform(low, high, size=(3, len(low)))
        written, error = 0, None
        for gen in range(200):
            stats = streams.serialize(
                streams.make("msgs_spec/msg/GenerationStats", generation=gen)
            )
            best = streams.serialize(
                streams.make("msgs_spec/msg/Genome", joints=2, values=genome[0])
            )
            try:
                rec.generation(gen, stats, best, genome, np.zeros(3))
                res(
                    Generation(
                        GenerationRecord(
                            gen, gen, 0.0, 0.0, 0.0, 0.0, 0.0, tuple(genome[0].tolist())
                        ),
                        genome,
                        Evaluation.of(np.zeros(3), np.zeros(3)),
                        genome[0],
                        0.0,
                        200,
                    )
                )
            except (BagError, ResultsError) as exc:
                error = str(exc)
                break
            written += 1
        assert error is not None and "No space left on device" in error and "\n" not in error, (
            error
        )
        assert written >= 2
        # What was finished stays readable by an independent reader; nothing torn is left.
        with AnyReader([disk / "bag"]) as r:
            gens = [
                r.deserialize(raw, c.msgtype).generation
                for c, _, raw in r.messages()
                if c.topic == "/generation_stats"
            ]
        assert gens[:written] == list(range(written)) and len(gens) in (written, written + 1)
        assert not list((disk / "bag").glob(".gen-*")) and not list((disk / "bag").glob(".*.tmp"))
        listed = yaml.safe_load((disk / "bag" / "metadata.yaml").read_text())[
            "rosbag2_bagfile_information"
        ]
        assert sorted(listed["relative_file_paths"]) == sorted(
            p.name for p in (disk / "bag").glob("bag_*")
        )
    finally:
        if res is not None:
            res.close()  # an open file keeps the mount busy
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_markers_sit_on_the_poses_and_an_episode_starts_by_clearing_them():
    """The recorded streams as a viewer reads them: every CUBE of /best/markers at the pose of
    the same body in /best/fish_poses (the default draws no lanes), and the first markers of an
    episode begin with a DELETEALL (action 3), the others not."""
    from controller_node import GenomeLayout
    from evolution_node.recorder import episode_messages
    from fluid_sim_node import SimConfig, open_world, streams

    low, high = GenomeLayout(2).init_bounds()
    genomes = np.random.default_rng(1).uniform(low, high, size=(3, len(low)))
    with open_world(SimConfig(batch_size=3)) as w:
        msgs, _, _ = episode_messages(w, genomes, 20, 0, 0, "/best/")
    store = streams.typestore()
    poses = [store.deserialize_cdr(d, t) for topic, t, _, d in msgs if topic == "/best/fish_poses"]
    marks = [store.deserialize_cdr(d, t) for topic, t, _, d in msgs if topic == "/best/markers"]
    assert len(poses) == len(marks) == 21
    for step, (pa, ma) in enumerate(zip(poses, marks)):
        actions = [m.action for m in ma.markers]
        cubes = [m for m in ma.markers if m.action == 0]
        assert actions[:1] == ([3] if step == 0 else [0]) and actions.count(3) == (step == 0)
        assert len(cubes) == len(pa.poses) == 9
        for cube, pose in zip(cubes, pa.poses):
            assert (cube.pose.position.x, cube.pose.position.y, cube.pose.position.z) == (
                pose.position.x,
                pose.position.y,
                pose.position.z,
            )


def test_a_sqlite3_bag_names_its_files_as_the_bag_does_inside_them_too(tmp_path):
    """rosbag2 keeps a copy of the metadata inside each .db3: it names the file as metadata.yaml
    does (not the writer's temporary `.gen-…` name) and says ros_distro jazzy."""
    import sqlite3

    from controller_node import GenomeLayout
    from evolution_node.recorder import BagRecorder
    from fluid_sim_node import SimConfig, streams

    rec = BagRecorder(
        tmp_path / "bag", sim=SimConfig(batch_size=1), steps=5, run_metadata={}, storage="sqlite3"
    )
    low, high = GenomeLayout(2).init_bounds()
    g = np.random.default_rng(0).uniform(low, high, size=(2, len(low)))
    for gen in range(2):
        rec.generation(
            gen,
            streams.serialize(streams.make("msgs_spec/msg/GenerationStats", generation=gen)),
            streams.serialize(streams.make("msgs_spec/msg/Genome", joints=2, values=g[0])),
            g,
            np.zeros(2),
        )
    listed = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    assert listed["relative_file_paths"] == ["bag_000000.db3", "bag_000001.db3"]
    for name in listed["relative_file_paths"]:
        (text,) = (
            sqlite3.connect(tmp_path / "bag" / name)
            .execute("SELECT metadata FROM metadata")
            .fetchone()
        )
        inner = yaml.safe_load(text)
        inner = inner.get("rosbag2_bagfile_information", inner)
        assert inner["relative_file_paths"] == [name] and [f["path"] for f in inner["files"]] == [
            name
        ]
        assert inner["ros_distro"] == "jazzy"
    with AnyReader([tmp_path / "bag"]) as r:  # still opens with an independent reader
        assert sum(1 for c, _, _ in r.messages() if c.topic == "/generation_stats") == 2


def test_watch_rate_paces_the_live_streams_at_sim_speed_and_the_bag_keeps_everything(
    procs, ros, tmp_path
):
    """watch_rate:=1: an episode of 60 steps of 1/60 s reaches a watcher over about 1 s (without
    it, in one burst), the last generation's episode arrives whole, the bag has every episode."""
    ns = namespace()
    start_pair(procs, ns)
    got = []
    topic = "/best/joint_states"
    ros.create_subscription(
        import_type(TOPICS[topic]), ns + topic, lambda m: got.append((time.monotonic(), m)), DEEP
    )
    for other, typename in TOPICS.items():  # wait_for_watchers: a watcher on every stream
        if other != topic:
            ros.create_subscription(
                import_type(typename),
                ns + other,
                lambda m: None,
                STATS_QOS if other in ("/generation_stats", "/best_genome") else DEEP,
            )
    bag = tmp_path / "watched"
    evo = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=3",
        "-p",
        "population:=4",
        "-p",
        f"steps:={STEPS}",
        "-p",
        f"bag:={bag}",
        "-p",
        "watch_rate:=1.0",
        "-p",
        "wait_for_watchers:=1",
        name="evo",
    )
    assert evo.wait(120) == 0, log_of(evo)
    wait_for(lambda: len(got) >= STEPS + 1, 10, "the last episode")
    with Reader(bag) as r:
        assert {c.topic: c.msgcount for c in r.connections}[topic] == 3 * (STEPS + 1)
    run = json.loads(
        yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"][
            "custom_data"
        ]["fluidfish.run"]
    )
    window = run["window_ns"]

    def stamp(m):
        return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec

    by_gen: dict = {}
    for t, m in got:
        by_gen.setdefault(stamp(m) // window, []).append((t, m))
    last = by_gen[max(by_gen)]
    assert max(by_gen) == 2 and len(last) == STEPS + 1  # the newest episode, whole
    assert [stamp(m) for _, m in last] == sorted(stamp(m) for _, m in last)
    spans = []
    for episode in by_gen.values():  # every one played is whole
        assert len(episode) == STEPS + 1
        spans.append(episode[-1][0] - episode[0][0])
    # Not faster than the fish swims: 60 steps of 1/60 s from first to last message. The times
    # are the receiving thread's, and on a loaded machine (seen: load 7 on the 2 cores) its first
    # messages can arrive late and the rest in a burst, so one episode spans 0.68 s: every one
    # spans far more than an unpaced burst (about 10 ms), and at least one the whole second.
    assert max(spans) >= STEPS / 60.0 * 0.95 and min(spans) >= 0.25, spans


def _layout_ids(node):
    if isinstance(node, str):
        return [node]
    return _layout_ids(node["first"]) + _layout_ids(node["second"])


def test_the_foxglove_layout_shows_what_a_bag_holds(recorded):
    """Every panel of the shipped layout reads a topic the bag has, and every plotted message
    path resolves, on the bag's own messages (read by rosbags), to a finite number."""
    import math
    import re

    from ament_index_python.packages import get_package_share_directory

    bag, _, _ = recorded
    layout = json.loads(
        (
            Path(get_package_share_directory("evolution_node")) / "config" / "foxglove_layout.json"
        ).read_text()
    )
    assert sorted(_layout_ids(layout["layout"])) == sorted(layout["configById"])
    with AnyReader([bag]) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        first = {}
        for c, _, raw in r.messages():
            first.setdefault(c.topic, r.deserialize(raw, c.msgtype))
    scene = layout["configById"]["3D!fish"]
    assert scene["followTf"] == "world"
    assert {t: types[t] for t in scene["topics"]} == {
        "/best/markers": "visualization_msgs/msg/MarkerArray",
        "/best/fish_poses": "geometry_msgs/msg/PoseArray",
    }
    assert first["/best/markers"].markers[-1].header.frame_id == "world"
    paths = [
        p["value"]
        for k, v in layout["configById"].items()
        if k.startswith("Plot!")
        for p in v["paths"]
    ]
    assert len(paths) >= 10
    for path in paths:
        topic, _, rest = path.partition(".")
        value = first[topic]
        for name, index in re.findall(r"(\w+)(?:\[(\d+)\])?", rest):
            value = getattr(value, name)
            if index:
                value = value[int(index)]
        assert isinstance(value, float) and math.isfinite(value), path


def _replay(bag, *args, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [str(BIN / "fluidfish"), "replay", str(bag), *args],
        stdout=subprocess.PIPE,
        stderr=kw.pop("stderr", subprocess.PIPE),
        text=True,
        **kw,
    )


def test_replay_from_an_offset_with_a_clock_of_its_own(recorded, ros):
    """`--start-offset 1 --clock 40 --rate 2`: the messages from 1 s into the bag on, every one;
    /clock at 40 Hz of wall time (not the bag's 60 Hz one) carrying the bag time playing, from
    the offset on and never backwards."""
    from rosgraph_msgs.msg import Clock

    bag, _, _ = recorded
    states, clocks = [], []
    ros.create_subscription(
        import_type(TOPICS["/best/joint_states"]), "/best/joint_states", states.append, DEEP
    )
    ros.create_subscription(Clock, "/clock", clocks.append, DEEP)
    p = _replay(
        bag,
        "--rate",
        "2",
        "--start-offset",
        "1",
        "--clock",
        "40",
        "--topics",
        "/best/joint_states",
        "/clock",
        "--wait-subscribers",
        "20",
        "--no-progress",
    )
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert "waiting up to 20 s for a subscriber on each of /best/joint_states" in err
    with Reader(bag) as r:
        times = sorted(
            t for c, t, _ in r.messages() if c.topic in ("/best/joint_states", "/clock")
        )
        wanted = sorted(t for c, t, _ in r.messages() if c.topic == "/best/joint_states")
    t0 = times[0] + 10**9
    wanted = [t for t in wanted if t >= t0]
    wait_for(lambda: len(states) == len(wanted), 10, "every joint state from the offset on")
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in states] == wanted
    ns = [c.clock.sec * 10**9 + c.clock.nanosec for c in clocks]
    wall = (times[-1] - t0) / 1e9 / 2
    assert ns and ns[0] >= t0 and ns == sorted(ns) and ns[-1] <= times[-1]
    assert 0.4 * 40 * wall <= len(ns) <= 1.6 * 40 * wall + 2, (len(ns), wall)


def test_replay_ends_on_ctrl_c_with_130_and_a_bad_offset_is_one_line(recorded):
    bag, _, _ = recorded
    p = _replay(bag, "--rate", "0.02", "--no-progress")
    time.sleep(6)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 130 and "fluidfish replay: interrupted" in err, (p.returncode, err)
    assert "Traceback" not in err
    bad = _replay(bag, "--start-offset", "1000")
    out, err = bad.communicate(timeout=60)
    assert bad.returncode == 2 and err.strip().splitlines()[-1].startswith(
        "fluidfish replay: error: --start-offset 1000 s is past the bag's last message"
    ), err


def test_replay_pauses_steps_and_resumes_from_the_keyboard(recorded, ros, tmp_path):
    """On a terminal (a pty here): --start-paused publishes nothing until a key; `s` three times
    publishes exactly the first three messages, in order; space plays the rest."""
    import pty

    bag, _, _ = recorded
    got = []
    topic = "/best/joint_states"
    ros.create_subscription(import_type(TOPICS[topic]), topic, got.append, DEEP)
    master, slave = pty.openpty()
    log = tmp_path / "replay.err"
    with open(log, "w") as err:
        p = _replay(
            bag,
            "--start-paused",
            "--topics",
            topic,
            "--wait-subscribers",
            "20",
            "--no-progress",
            stdin=slave,
            stderr=err,
        )
    try:
        wait_for(lambda: "(space: pause/resume" in log.read_text(), 60, "the replay's start line")
        time.sleep(1.0)
        assert got == []  # paused
        for _ in range(3):
            os.write(master, b"s")
            time.sleep(0.3)
        wait_for(lambda: len(got) >= 3, 10, "three stepped messages")
        time.sleep(1.0)
        assert len(got) == 3
        with Reader(bag) as r:
            recorded_t = sorted(t for c, t, _ in r.messages() if c.topic == topic)
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got]
        assert stamps == recorded_t[:3]
        os.write(master, b" ")
        assert p.wait(60) == 0, log.read_text()
        wait_for(lambda: len(got) == len(recorded_t), 10, "the rest after space")
    finally:
        if p.poll() is None:
            p.kill()
        os.close(master)
        os.close(slave)


def test_replay_serves_the_bag_to_a_foxglove_client_and_a_taken_port_is_one_line(recorded):
    """`fluidfish replay BAG --foxglove 0`: a client of the Foxglove WebSocket protocol that
    connects during --delay gets every message of the topics it asks for, in the bag's order,
    its bytes and its bag time as the log time. A port already taken is one line."""
    import socket

    from tests.foxglove_client import FoxgloveClient

    bag, _, _ = recorded
    p = _replay(bag, "--rate", "4", "--delay", "4", "--no-progress", "--foxglove", "0")
    try:
        first = p.stderr.readline()
        assert first.startswith("fluidfish replay: Foxglove WebSocket server on ws://127.0.0.1:")
        url = first.split(" on ")[1].split()[0]
        wanted = ["/best/markers", "/generation_stats"]
        client = FoxgloveClient(url, wanted)
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        assert client.wait_closed(30)
    finally:
        if p.poll() is None:
            p.kill()
    with Reader(bag) as r:
        expected = [(c.topic, t, bytes(d)) for c, t, d in r.messages() if c.topic in wanted]
    assert client.channels["/best/markers"]["schemaName"] == "visualization_msgs/msg/MarkerArray"
    assert sorted(client.messages, key=lambda m: m[1]) == sorted(expected, key=lambda m: m[1])
    assert [m[1] for m in client.messages] == sorted(m[1] for m in client.messages)

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        bad = _replay(bag, "--foxglove", str(port))
        out, err = bad.communicate(timeout=60)
    assert bad.returncode == 2 and err.strip().splitlines() == [
        f"fluidfish replay: error: --foxglove {port}: cannot serve on 127.0.0.1: Failed to "
        "bind port: Address already in use (os error 98)"
    ], err


def test_the_bag_holds_the_fish_the_simulator_described(recorded):
    """/robot_description is in the bag once, at the run's start, read by rosbags (not the
    project's reader), and is the very URDF a subscriber got from the simulator during the run:
    a chain of the run's boxes and hinges (body.parse_urdf)."""
    bag, counts, _ = recorded
    from rosbags.highlevel import AnyReader

    from fluid_sim_node.body import parse_urdf

    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == "/robot_description"]
        got = [
            (t, r.deserialize(raw, c.msgtype).data) for c, t, raw in r.messages(connections=conns)
        ]
    assert len(got) == 1 and got[0][0] == 0, [t for t, _ in got]
    live = counts["live_description"]
    assert live, "no robot_description reached a transient-local subscriber during the run"
    assert got[0][1] == live[-1]
    body = parse_urdf(got[0][1])
    assert len(body.joints) == run_meta(bag)["sim"]["joints"]
