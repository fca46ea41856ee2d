"""Two hosts on this machine: two network namespaces joined by a veth pair, a worker in one, the
evolution node and a second worker in the other; DDS over UDP only (no shared-memory shortcut
between the namespaces), discovery by multicast on the veth link. One run evaluated across them
equals the in-process run."""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.rosutil import in_process

pytestmark = pytest.mark.ros
FLUIDFISH = Path(sys.prefix) / "bin" / "fluidfish"
EVOLUTION = Path(sys.prefix) / "bin" / "evolution_node"


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True)


def _netns_available() -> str | None:
    """Why network namespaces cannot be used here, or None."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return "creating network namespaces needs root (CAP_SYS_ADMIN)"
    probe = f"ffprobe{os.getpid()}"
    r = _ip("netns", "add", probe)
    if r.returncode != 0:
        return f"`ip netns add` fails here: {r.stderr.strip()}"
    _ip("netns", "del", probe)
    return None


@pytest.fixture
def two_hosts():
    why = _netns_available()
    if why:
        pytest.skip(f"{why}; the cross-process path is tested in test_workers.py")
    a, b = f"ffa{os.getpid()}", f"ffb{os.getpid()}"
    va, vb = f"va{os.getpid()}"[:15], f"vb{os.getpid()}"[:15]
    steps = [
        ("netns", "add", a),
        ("netns", "add", b),
        ("link", "add", va, "type", "veth", "peer", "name", vb),
        ("link", "set", va, "netns", a),
        ("link", "set", vb, "netns", b),
        ("-n", a, "addr", "add", "10.77.0.1/24", "dev", va),
        ("-n", b, "addr", "add", "10.77.0.2/24", "dev", vb),
    ]
    for ns, dev in ((a, va), (b, vb)):
        steps += [
            ("-n", ns, "link", "set", "lo", "up"),
            ("-n", ns, "link", "set", dev, "up"),
            ("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev),
        ]  # DDS discovery multicast
    try:
        for s in steps:
            r = _ip(*s)
            assert r.returncode == 0, f"ip {' '.join(s)}: {r.stderr}"
        yield a, b, vb
    finally:
        _ip("netns", "del", a)
        _ip("netns", "del", b)


def rx_bytes(ns: str, dev: str) -> int:
    return int(
        _ip("-n", ns, "-j", "-s", "link", "show", dev)
        .stdout.split('"rx":{"bytes":')[1]
        .split(",")[0]
    )


def test_one_generation_is_evaluated_across_two_network_namespaces(two_hosts, tmp_path):
    a, b, vb = two_hosts
    env = dict(
        os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", FASTDDS_BUILTIN_TRANSPORTS="UDPv4"
    )
    procs = []

    def start(ns: str, argv: list, log: str):
        p = subprocess.Popen(
            ["ip", "netns", "exec", ns, *map(str, argv)],
            env=env,
            start_new_session=True,
            stdout=open(tmp_path / log, "w"),
            stderr=subprocess.STDOUT,
        )
        procs.append(p)
        return p

    try:
        start(b, [FLUIDFISH, "worker", "--namespace", "w1"], "w1.log")
        start(a, [FLUIDFISH, "worker", "--namespace", "w0"], "w0.log")
        before = rx_bytes(b, vb)
        out = tmp_path / "run"
        evo = start(
            a,
            [
                EVOLUTION,
                "--ros-args",
                "-p",
                "workers:=[/w0,/w1]",
                "-p",
                "generations:=2",
                "-p",
                "population:=6",
                "-p",
                "steps:=60",
                "-p",
                "server_wait:=60.0",
                "-p",
                f"out_dir:={out}",
            ],
            "evo.log",
        )
        assert evo.wait(180) == 0, (tmp_path / "evo.log").read_text() + (
            tmp_path / "w1.log"
        ).read_text()
        assert "2 worker(s)" in (tmp_path / "evo.log").read_text()
        ref = in_process(6, 2, 60)
        rows = list(csv.DictReader(open(out / "generations.csv")))
        assert [float(r["best_fitness"]) for r in rows] == [float(f.max()) for f in ref]
        assert [float(r["mean_fitness"]) for r in rows] == [float(np.mean(f)) for f in ref]
        # The far worker's joint states and commands crossed the veth: 2 x 60 steps of traffic.
        assert rx_bytes(b, vb) - before > 50_000
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
