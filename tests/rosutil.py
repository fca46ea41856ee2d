"""Helpers for tests that start real node processes and talk to them over real ROS."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

BIN = Path(sys.prefix) / "bin"


class Procs:
    """Node processes started by one test; all are stopped at teardown, also on failure."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.items: list[tuple[subprocess.Popen, Path]] = []

    def start(self, exe: str, *ros_args: str, name: str | None = None) -> subprocess.Popen:
        """The console script `exe` with `--ros-args ros_args`."""
        return self.spawn(
            [str(BIN / exe)] + (["--ros-args", *ros_args] if ros_args else []), name=name or exe
        )

    def spawn(self, argv: list[str], name: str) -> subprocess.Popen:
        """A process of exactly this command line, its output in the test's folder."""
        log = self.tmp / f"{name}-{len(self.items)}.log"
        p = subprocess.Popen(
            argv, stdout=open(log, "w"), stderr=subprocess.STDOUT, start_new_session=True
        )
        p.log = log
        self.items.append((p, log))
        return p

    def stop(self) -> None:
        for sig in (signal.SIGINT, signal.SIGKILL):
            for p, _ in self.items:
                if p.poll() is None:
                    try:
                        os.killpg(p.pid, sig)
                    except ProcessLookupError:
                        pass
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline and any(p.poll() is None for p, _ in self.items):
                time.sleep(0.05)


def log_of(p) -> str:
    return Path(p.log).read_text()


def wait_for(predicate, timeout: float, what: str, extra=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(
        f"timeout after {timeout} s waiting for {what}" + (f" ({extra()})" if extra else "")
    )


def wait_future(future, timeout: float = 30.0):
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    if not done.wait(timeout):
        raise AssertionError(f"no answer within {timeout} s")
    return future.result()


def call(client, request, timeout: float = 30.0):
    """A service call answered within `timeout`. The request is sent again once, half-way: on a
    loaded machine a server can answer before DDS has matched its reply writer to this client
    (wait_for_service sees the request side only), and that answer is lost. Every service the
    tests call twice this way is idempotent (parameters, genomes between episodes, reset)."""
    assert client.wait_for_service(timeout_sec=timeout), f"service {client.srv_name} not available"
    try:
        return wait_future(client.call_async(request), timeout / 2)
    except AssertionError:
        return wait_future(client.call_async(request), timeout / 2)


_ns = itertools.count()


def namespace() -> str:
    """A fresh namespace per test, so tests never hear each other's nodes."""
    return f"/t{next(_ns)}_{int(time.time() * 1000) % 100000}"


def start_pair(procs, ns, *sim_args):
    """A fluid_sim and an ann_controller in namespace ns; the simulator's process."""
    sim = procs.start("fluid_sim_node", "-r", f"__ns:={ns}", *sim_args, name="sim")
    procs.start("controller_node", "-r", f"__ns:={ns}", name="ctl")
    return sim


def in_process(population: int, generations: int, steps: int, seed: int = 1) -> list:
    """Every generation's per-genome fitness of an RCGA run of 2-joint fish in water, computed
    in-process: the reference a run through the nodes must equal bit for bit."""
    from controller_node import GenomeLayout
    from evolution_node import Evaluator, GAConfig, make_optimizer
    from fluid_sim_node import SimConfig

    opt = make_optimizer(
        "rcga", GenomeLayout(2), GAConfig(population=population, generations=generations), seed
    )
    out = []
    with Evaluator(SimConfig(batch_size=population), steps=steps) as ev:
        for _ in range(generations):
            f = ev.evaluate(opt.ask()).fitness
            opt.tell(f)
            out.append(f)
    return out
