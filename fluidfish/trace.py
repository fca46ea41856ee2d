"""Trace points on the lockstep's per-step path: where a step's time goes between two processes.

Off unless a process starts with ``FLUIDFISH_TRACE=DIR`` in its environment; then every point
records (point, CLOCK_MONOTONIC ns, the calling thread's CPU ns), and at exit the process
writes ``DIR/<role>-<pid>.npz`` with the points and its own CPU account from its first point
on (user and system seconds, voluntary and involuntary context switches, its garbage
collections: count, full ones, seconds), and each live thread's CPU seconds by name over its
life. CLOCK_MONOTONIC is one clock for every process of the machine, so the simulator's and the
controller's points interleave into one timeline (`fluidfish_lab.bench.breakdown` reads them).
Off, a point costs its call site one attribute read and a branch:
``if trace.ON: trace.point(trace.SIM_WOKE)``.

No rclpy here: the points sit in the nodes and in `fluidfish.node.MessageTaker`, and the
reader is a pure core.
"""

from __future__ import annotations

import atexit
import gc
import os
import resource
import time
from pathlib import Path

import numpy as np

__all__ = ["ON", "POINTS", "EPISODE_POINTS", "NAMES", "point", "start", "write"]

#: The per-step chain, in the order a lockstep step passes them (DESIGN.md section 5).
POINTS = (
    "sim publishes",  # the simulator starts packing the state of step t
    "sim published",  # ... it is handed to DDS
    "ctl woke",  # the controller's wait set returned with the state ready
    "ctl took",  # ... the state's bytes taken from DDS
    "ctl read",  # ... parsed (fluidfish.cdr)
    "ctl computed",  # ... the 30 networks ran
    "ctl published",  # ... the command packed and handed to DDS
    "sim woke",  # the simulator's wait set returned with the command ready
    "sim took",  # ... its bytes taken from DDS
    "sim checked",  # ... parsed and checked against the state it answers
    "sim stepped",  # ... the physics advanced to t + 1
)
#: Points between two episodes (the evolution node's run thread, the set_genomes service, the
#: episode action); they follow the chain's codes.
EPISODE_POINTS = (
    "evo result",  # the evolution node has read the episode's result
    "evo sends genomes",  # ... the next generation's genomes go to the controller
    "ctl genomes set",  # the controller's set_genomes has built the networks
    "evo sends goal",  # the evolution node has the controller's answer, sends the goal
    "sim goal",  # the simulator's action thread starts the episode
    "evo goal accepted",  # the evolution node has the goal's acceptance
)
(
    SIM_PUBLISHES,
    SIM_PUBLISHED,
    CTL_WOKE,
    CTL_TOOK,
    CTL_READ,
    CTL_COMPUTED,
    CTL_PUBLISHED,
    SIM_WOKE,
    SIM_TOOK,
    SIM_CHECKED,
    SIM_STEPPED,
) = range(len(POINTS))
(
    EVO_RESULT,
    EVO_SENDS_GENOMES,
    CTL_GENOMES_SET,
    EVO_SENDS_GOAL,
    SIM_GOAL,
    EVO_GOAL_ACCEPTED,
) = range(len(POINTS), len(POINTS) + len(EPISODE_POINTS))
NAMES = POINTS + EPISODE_POINTS

_DIR = os.environ.get("FLUIDFISH_TRACE") or None
#: True when this process records its points.
ON = _DIR is not None
_points: list[int] = []
_times: list[int] = []
_cpu_times: list[int] = []  # the calling thread's CPU time at each point, ns
_role = ["process"]
_clock = time.clock_gettime_ns
_MONOTONIC = time.CLOCK_MONOTONIC
_THREAD_CPU = time.CLOCK_THREAD_CPUTIME_ID


def point(code: int) -> None:
    """Record that this process passed point `code` now (call only when ON)."""
    if not _points:  # the CPU account counts from the first point on
        _usage0[:] = _usage()
    _points.append(code)
    _times.append(_clock(_MONOTONIC))
    _cpu_times.append(_clock(_THREAD_CPU))


_usage0 = [0.0, 0.0, 0.0, 0.0]


def _usage() -> list[float]:
    u = resource.getrusage(resource.RUSAGE_SELF)
    return [u.ru_utime, u.ru_stime, u.ru_nvcsw, u.ru_nivcsw]


_gc = [0, 0, 0.0]  # collections, of them full ones, seconds in them
_gc_began = [0]


def _on_gc(phase: str, info: dict) -> None:
    if phase == "start":
        _gc_began[0] = _clock(_MONOTONIC)
    elif _points:  # collections are counted from the first point on, as the CPU
        _gc[0] += 1
        _gc[1] += info["generation"] == 2
        _gc[2] += (_clock(_MONOTONIC) - _gc_began[0]) * 1e-9


def start(role: str) -> None:
    """Name this process's trace file (`role`-pid.npz), watch its garbage collections, and
    write it at exit; a no-op when off."""
    if ON:
        _role[0] = role
        gc.callbacks.append(_on_gc)
        atexit.register(write)


def _threads() -> tuple[list[str], list[float]]:
    """(name, CPU seconds) of each thread of this process, from /proc."""
    names, cpu = [], []
    tick = os.sysconf("SC_CLK_TCK")
    for task in Path("/proc/self/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # the thread ended meanwhile
            continue
        names.append(name)
        cpu.append((int(fields[11]) + int(fields[12])) / tick)  # utime + stime
    return names, cpu


def write() -> Path | None:
    """Write this process's points and CPU account to FLUIDFISH_TRACE (idempotent)."""
    if not ON:
        return None
    usage = np.array(_usage()) - np.array(_usage0)
    names, cpu = _threads()
    path = Path(_DIR) / f"{_role[0]}-{os.getpid()}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        points=np.array(_points, dtype=np.int8),
        times=np.array(_times, dtype=np.int64),
        cpu_times=np.array(_cpu_times, dtype=np.int64),
        usage=usage,
        thread_names=np.array(names),
        thread_cpu=np.array(cpu),
        gc=np.array(_gc, dtype=float),
    )
    return path
