"""`fluidfish node|topic|param|bag`: the inspection verbs against real node processes of a
running evolution (in its own namespace of the session's domain), and `bag info` against the
bag's metadata and the reference mcap reader."""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from tests.rosutil import namespace, start_pair, wait_for

FLUIDFISH = str(Path(sys.prefix) / "bin" / "fluidfish")
pytestmark = pytest.mark.ros


def ff(*args, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [FLUIDFISH, *args], capture_output=True, text=True, timeout=timeout, env=os.environ
    )


def said(p: subprocess.CompletedProcess) -> list[str]:
    """A verb's stderr lines without its "waiting for ..." line: whether a verb has to wait for
    discovery depends on the machine's load, what it then says does not."""
    return [line for line in p.stderr.strip().splitlines() if not line.startswith("waiting for ")]


def until_interrupted(args, seconds: float, enough=None) -> subprocess.CompletedProcess:
    """A verb that runs until Ctrl-C, given one after `seconds`, or as soon as `enough(stdout
    so far)` holds (then `seconds` is only the limit: a loaded machine may take long to start
    the verb and discover the graph)."""
    p = subprocess.Popen(
        [FLUIDFISH, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    lines: list = []
    reader = threading.Thread(target=lambda: lines.extend(iter(p.stdout.readline, "")))
    reader.start()
    end = time.monotonic() + seconds
    while time.monotonic() < end and p.poll() is None:
        if enough is not None and enough("".join(lines)):
            break
        time.sleep(0.1)
    p.send_signal(signal.SIGINT)
    err = p.communicate(timeout=30)[1]
    reader.join(10)
    return subprocess.CompletedProcess(p.args, p.returncode, "".join(lines), err)


def rows(out: Path) -> int:
    try:
        with open(out / "generations.csv", newline="") as fh:
            return max(0, sum(1 for _ in csv.reader(fh)) - 1)
    except FileNotFoundError:
        return 0


@pytest.fixture
def running(procs, tmp_path):
    """A long evolution in namespace ns: (ns, its results folder)."""
    ns = namespace()
    start_pair(procs, ns)
    out = tmp_path / "run"
    procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=100000",
        "-p",
        "population:=4",
        "-p",
        "steps:=20",
        "-p",
        f"out_dir:={out}",
        name="evo",
    )
    return ns, out


def test_the_inspection_verbs_see_a_running_evolution_as_ros2_would(running):
    ns, out = running
    wait_for(lambda: rows(out) >= 21, 120, "generation 20 of the run")

    # A late joiner of generation_stats gets every generation so far, from 0, in order.
    echo = until_interrupted(
        ["topic", "echo", f"{ns}/generation_stats", "--field", "generation"],
        60,
        enough=lambda out: out.count("---") >= 21,
    )
    assert echo.returncode == 0, echo.stderr
    got = [int(x) for x in echo.stdout.split("---") if x.strip()]
    assert len(got) >= 21 and got == list(range(len(got))), got[:30]

    # Each `node list` is a new participant that discovers the graph within its spin time (2 s,
    # then while it changes). On a fresh clone's loaded suite one run once missed the
    # controller's participant altogether (2026-12-21), as `ros2 node list` can: asked again.
    def all_listed() -> bool:
        listed = ff("node", "list").stdout.split()
        return all(f"{ns}/{n}" in listed for n in ("fluid_sim", "ann_controller", "evolution"))

    wait_for(all_listed, 60, "the three nodes in `fluidfish node list`")
    info = ff("node", "info", f"{ns}/fluid_sim")
    assert info.returncode == 0, info.stderr
    assert f"  Action Servers:\n    {ns}/run_episode: msgs_spec/action/RunEpisode" in info.stdout

    topics = ff("topic", "list", "-t").stdout.splitlines()
    assert f"{ns}/generation_stats [msgs_spec/msg/GenerationStats]" in topics
    assert not any("/_action/" in t for t in topics)  # hidden, as ros2 hides them
    tinfo = ff("topic", "info", f"{ns}/generation_stats", "-v").stdout
    assert "Type: msgs_spec/msg/GenerationStats" in tinfo and "Publisher count: 1" in tinfo
    assert "Durability: TRANSIENT_LOCAL" in tinfo and "Node name: evolution" in tinfo

    # A closed stdout ends the verb quietly (no BrokenPipeError traceback), exit 0 or 141.
    piped = subprocess.run(
        [
            "bash",
            "-o",
            "pipefail",
            "-c",
            f"{FLUIDFISH} topic echo {ns}/generation_stats | head -n 1",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert piped.returncode in (0, 141), piped.stderr
    assert piped.stdout.startswith("header:") and "Traceback" not in piped.stderr, piped.stderr

    once = ff("topic", "echo", f"{ns}/best_genome", "--once", "--field", "joints")
    assert once.returncode == 0 and once.stdout == "2\n---\n", (once.stdout, once.stderr)

    hz = until_interrupted(["topic", "hz", f"{ns}/clock"], 12)
    assert hz.returncode == 0, hz.stderr
    rates = [float(x.split(":")[1]) for x in hz.stdout.splitlines() if x.startswith("average")]
    assert rates and all(r > 1 for r in rates), hz.stdout

    sim = f"{ns}/fluid_sim"
    assert ff("param", "get", sim, "fluid_density").stdout == "Double value is: 998.2\n"
    assert "fluid_density" in ff("param", "list", sim).stdout.split()
    described = ff("param", "describe", sim, "max_torque").stdout
    assert "Type: double" in described and "Min value: 0.0" in described
    dumped = yaml.safe_load(ff("param", "dump", f"{ns}/ann_controller").stdout)
    assert dumped[f"{ns}/ann_controller"]["ros__parameters"]["joints"] == 2

    typo = ff("param", "get", sim, "fluid_densty")
    assert typo.returncode == 2 and said(typo) == [
        f"fluidfish param: error: node {sim} has no parameter 'fluid_densty'; did you mean "
        "fluid_density?"
    ]
    refused = ff("param", "set", sim, "fluid_density", "500.0")
    assert refused.returncode == 1 and said(refused)[0].startswith("Setting parameter failed: ")
    assert ff("param", "get", sim, "fluid_density").stdout == "Double value is: 998.2\n"
    missing = ff("node", "info", f"{ns}/nobody", "--spin-time", "0.5", "--timeout", "1")
    assert missing.returncode == 2 and "is not in the graph after 1 s" in missing.stderr
    assert missing.stderr.startswith(f"waiting for node {ns}/nobody (up to --timeout 1 s)")


def test_bag_info_agrees_with_the_metadata_and_the_mcap_reader(procs, tmp_path):
    from mcap.reader import make_reader

    bag = tmp_path / "bag"
    p = ff(
        "evolve",
        "--generations",
        "2",
        "--population",
        "4",
        "--steps",
        "20",
        "--out",
        str(tmp_path / "run"),
        "--bag",
        str(bag),
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    text = ff("bag", "info", str(bag)).stdout
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts: dict[str, int] = {}
    for f in meta["relative_file_paths"]:
        with open(bag / f, "rb") as fh:
            for _, channel, _ in make_reader(fh).iter_messages():
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert f"Messages:          {sum(counts.values())}\n" in text
    assert sum(counts.values()) == meta["message_count"]
    for t in meta["topics_with_message_count"]:
        name = t["topic_metadata"]["name"]
        assert (
            f"Topic: {name} | Type: {t['topic_metadata']['type']} | Count: {counts[name]} |"
            in (text)
        )
    assert "Run:               rcga, seed 1, 2 generations x 4, 20 steps an episode" in text
    assert "QoS: reliable, transient_local, keep_last 1000" in text  # /generation_stats
    bad = ff("bag", "info", str(tmp_path))
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        f"fluidfish bag: error: {tmp_path} is not a rosbag2 bag (no metadata.yaml in it; a bag "
        "is a folder, or one .mcap file)"
    ]
    # One storage file, as `ros2 bag info FILE.mcap` takes it: its own counts (the mcap reader's).
    first = meta["relative_file_paths"][0]
    with open(bag / first, "rb") as fh:
        own = sum(1 for _ in make_reader(fh).iter_messages())
    single = ff("bag", "info", str(bag / first))
    assert single.returncode == 0, single.stderr
    assert f"Messages:          {own}\n" in single.stdout
    # The same bag with that file cut in half: named, exit 1, the info still printed.
    torn = tmp_path / "torn"
    shutil.copytree(bag, torn)
    data = (torn / first).read_bytes()
    (torn / first).write_bytes(data[: len(data) // 2])
    hurt = ff("bag", "info", str(torn))
    assert hurt.returncode == 1 and "Messages:" in hurt.stdout
    lines = hurt.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"fluidfish bag: damaged: {first}: damaged, ")


def _evolution(procs, ns, generations: int, tmp_path):
    start_pair(procs, ns)
    return procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        f"generations:={generations}",
        "-p",
        "population:=4",
        "-p",
        "steps:=20",
        "-p",
        f"out_dir:={tmp_path / 'run'}",
        name="evo",
    )


def test_watch_follows_a_run_to_its_end_in_plain_lines(procs, tmp_path):
    """Not on a terminal: one line a generation, from 0 to the last, then `finished` and exit
    0. Started before the run: it waits for the node, as ros2's clients do (no discovery
    window decides)."""
    ns = namespace()
    watch = subprocess.Popen(
        [FLUIDFISH, "watch", f"{ns}/evolution", "--timeout", "180"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _evolution(procs, ns, 60, tmp_path)
        out, err = watch.communicate(timeout=240)
    finally:
        watch.kill()
    p = subprocess.CompletedProcess(watch.args, watch.returncode, out, err)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0].startswith(f"Fluid Fish evolution {ns}/evolution: rcga, seed 1, 4 x 60")
    gens = [int(x.split()[1]) for x in lines if x.startswith("generation")]
    assert gens == list(range(60)) and lines[-1] == "fluidfish watch: finished"
    last = next(x for x in lines if x.startswith("generation 59 (60 of 60):"))
    with open(tmp_path / "run" / "generations.csv", newline="") as fh:
        final = list(csv.DictReader(fh))[-1]
    assert f"best so far {float(final['best_fitness_so_far']):.6f}" in last


@pytest.mark.skipif(not shutil.which("tmux"), reason="tmux is not installed (the screen test)")
def test_watch_draws_its_dashboard_in_a_terminal(procs, tmp_path):
    """The dashboard in a real terminal (a tmux pane, its screen read back)."""
    ns = namespace()
    _evolution(procs, ns, 100000, tmp_path)
    wait_for(lambda: rows(tmp_path / "run") >= 3, 120, "the run's first generations")
    session = f"watch{os.getpid()}"
    env = " ".join(
        f"{k}={os.environ[k]}"
        for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "AMENT_PREFIX_PATH")
    )
    subprocess.run(
        [
            "tmux",
            "new-session",
            "-d",
            "-s",
            session,
            "-x",
            "140",
            "-y",
            "30",
            f"env {env} {FLUIDFISH} watch {ns}/evolution; sleep 30",
        ],
        check=True,
    )
    try:

        def screen():
            return subprocess.run(
                ["tmux", "capture-pane", "-t", session, "-p"], capture_output=True, text=True
            ).stdout

        wait_for(lambda: "time left" in screen(), 60, "the dashboard", screen)
        text = screen()
        assert f"Fluid Fish evolution {ns}/evolution: rcga" in text
        assert "gen      best      mean" in text and "best so far" in text
        assert "workers: the pair in its namespace" in text
    finally:
        subprocess.run(["tmux", "kill-session", "-t", session], capture_output=True)


def _bag_messages(bag: Path) -> tuple[dict, dict]:
    """The bag read by the reference mcap reader: {topic: [message bytes]} and {schema name:
    its ros2msg text}."""
    from mcap.reader import make_reader

    msgs: dict = {}
    schemas: dict = {}
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            for schema, channel, message in make_reader(fh).iter_messages():
                msgs.setdefault(channel.topic, []).append(message.data)
                schemas[schema.name] = schema.data.decode()
    return msgs, schemas


def test_watch_serves_the_run_to_a_foxglove_client_as_the_bag_holds_it(procs, tmp_path):
    """`fluidfish watch --foxglove 0`: a client of the Foxglove WebSocket protocol gets every
    recorded topic advertised with the bag's own ros2msg schema, every generation from 0 (it
    joins late), and the best fish's boxes and joint states as the very bytes the bag holds."""
    from fluid_sim_node import streams
    from tests.foxglove_client import FoxgloveClient

    ns = namespace()
    start_pair(procs, ns)
    bag = tmp_path / "bag"
    gens = 12
    evo = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        f"generations:={gens}",
        "-p",
        "population:=4",
        "-p",
        "steps:=20",
        "-p",
        f"bag:={bag}",
        "-p",
        "watch_rate:=2.0",
        "-p",
        "wait_for_watchers:=1",  # starts once watch subscribes to every stream
        "-p",
        f"out_dir:={tmp_path / 'run'}",
        name="evo",
    )
    watch = subprocess.Popen(
        [FLUIDFISH, "watch", f"{ns}/evolution", "--plain", "--foxglove", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = watch.stdout.readline()
        assert first.startswith("fluidfish watch: Foxglove WebSocket server on ws://127.0.0.1:")
        url = first.split(" on ")[1].split()[0]
        assert first.rstrip().endswith("evolution_node/config/foxglove_layout.json)")
        wanted = [f"{ns}/generation_stats", f"{ns}/best/markers", f"{ns}/best/joint_states"]
        # Joins late: once the first generations are over, with the run held still (SIGSTOP)
        # while the client connects, so that at least one episode (the last, which a finished
        # run plays whole) starts after it has subscribed, however fast the machine runs.
        while not watch.stdout.readline().startswith("generation 1 "):
            assert watch.poll() is None, watch.stderr.read()
        os.kill(evo.pid, signal.SIGSTOP)
        try:
            client = FoxgloveClient(url, wanted)
        finally:
            os.kill(evo.pid, signal.SIGCONT)
        out, err = watch.communicate(timeout=240)
        assert watch.returncode == 0, err
        assert out.splitlines()[-1] == "fluidfish watch: finished"
        assert client.wait_closed(30)  # the server stops with watch
    finally:
        if watch.poll() is None:
            watch.kill()
    recorded, schemas = _bag_messages(bag)
    # Every recorded topic advertised, as foxglove_bridge would: CDR with the bag's schema.
    assert set(client.channels) == {ns + t for t in recorded if t != "/clock"}
    for topic, channel in client.channels.items():
        assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg"
        assert channel["schema"] == schemas[channel["schemaName"]], topic
    store = streams.typestore()
    got = [
        store.deserialize_cdr(data, "msgs_spec/msg/GenerationStats").generation
        for data in client.of(f"{ns}/generation_stats")
    ]
    assert got == list(range(gens))  # the kept ones first, then each as it comes, once
    for stream in ("/best/markers", "/best/joint_states"):
        live = client.of(ns + stream)
        assert len(live) >= 20, (stream, len(live))  # at least one whole episode
        # The bytes the bag holds, as DDS carries them: padded with zeros to a multiple of 4.
        bagged = {b + bytes(-len(b) % 4) for b in recorded[stream]}
        assert all(data in bagged for data in live), stream
    boxes = store.deserialize_cdr(
        client.of(f"{ns}/best/markers")[-1], "visualization_msgs/msg/MarkerArray"
    )
    cubes = [m for m in boxes.markers if m.type == 1]
    assert [(m.ns, m.id) for m in cubes] == [("fish0", 0), ("fish0", 1), ("fish0", 2)]
    joints = store.deserialize_cdr(
        client.of(f"{ns}/best/joint_states")[-1], "sensor_msgs/msg/JointState"
    )
    assert len(joints.position) == 2


def test_a_verb_waits_for_the_node_it_names_and_says_so(procs):
    """`param get` of a simulator that is not started yet says it waits, then answers once the
    node comes (as ros2's clients wait), instead of failing on one discovery window."""
    ns = namespace()
    p = subprocess.Popen(
        [FLUIDFISH, "param", "get", f"{ns}/fluid_sim", "fluid_density", "--timeout", "120"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = p.stderr.readline()  # blocks until the verb says it waits
        assert first.startswith(f"waiting for node {ns}/fluid_sim (up to --timeout 120 s)"), first
        procs.start("fluid_sim_node", "-r", f"__ns:={ns}", name="sim")
        out, err = p.communicate(timeout=150)
    finally:
        p.kill()
    assert p.returncode == 0, err
    assert out == "Double value is: 998.2\n"
    # An integer typed for a double parameter is the double (as the node declares it).
    sim = f"{ns}/fluid_sim"
    assert ff("param", "set", sim, "fluid_density", "1000").returncode == 0
    assert ff("param", "get", sim, "fluid_density").stdout == "Double value is: 1000.0\n"
