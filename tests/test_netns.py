"""Two hosts on this machine: two network namespaces joined by a veth pair, a worker in one, the
evolution node and a second worker in the other; DDS over UDP only (no shared-memory shortcut
between the namespaces), discovery by multicast on the veth link. One run evaluated across them
equals the in-process run."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.netns import rx_bytes, two_hosts  # noqa: F401 - the fixture
from tests.rosutil import in_process

pytestmark = pytest.mark.ros
FLUIDFISH = Path(sys.prefix) / "bin" / "fluidfish"
EVOLUTION = Path(sys.prefix) / "bin" / "evolution_node"


def test_one_generation_is_evaluated_across_two_network_namespaces(two_hosts, tmp_path):  # noqa: F811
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
