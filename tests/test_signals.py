"""Signals from real users: Ctrl-C and SIGTERM end a run with the right exit code and a line
saying how far it got; no node outlives `fluidfish evolve`, even one killed with SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.rosutil import wait_for

FLUIDFISH = Path(sys.prefix) / "bin" / "fluidfish"
pytestmark = pytest.mark.ros


def children_of(pid: int) -> list[int]:
    """Direct children of `pid`, from /proc."""
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def start_evolve(out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [
            str(FLUIDFISH),
            "evolve",
            "--generations",
            "200",
            "--population",
            "4",
            "--steps",
            "60",
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def generations_written(out: Path) -> int:
    try:
        return len((out / "generations.csv").read_text().splitlines()) - 1
    except OSError:
        return 0


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_to_evolve_stops_every_node_and_says_how_far(sig, code, tmp_path):
    out = tmp_path / "run"
    p = start_evolve(out)
    try:
        wait_for(lambda: generations_written(out) >= 2, 120, "two finished generations")
        kids = children_of(p.pid)
        assert len(kids) == 3
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
        assert p.returncode == code, err
        done = generations_written(out)
        assert f"interrupted after generation {done - 1} ({done} of 200 finished)" in err
        assert "Traceback" not in err
        wait_for(lambda: not any(alive(k) for k in kids), 10, "every node to exit")
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)


def test_nodes_die_with_a_sigkilled_evolve(tmp_path):
    out = tmp_path / "run"
    p = start_evolve(out)
    kids = []
    try:
        wait_for(lambda: generations_written(out) >= 1, 120, "a finished generation")
        kids = children_of(p.pid)
        assert len(kids) == 3
        p.kill()
        p.wait(10)
        wait_for(
            lambda: not any(alive(k) for k in kids),
            20,
            "the orphaned nodes to exit",
            extra=lambda: [
                Path(f"/proc/{k}/cmdline").read_text().replace("\0", " ")[:80]
                for k in kids
                if alive(k)
            ],
        )
    finally:
        for k in kids:
            if alive(k):
                os.kill(k, signal.SIGKILL)


def test_ctrl_c_to_the_evolution_node_reports_an_interrupted_run(procs, tmp_path):
    ns = f"/sig_{os.getpid()}"
    procs.start("fluid_sim_node", "-r", f"__ns:={ns}")
    procs.start("controller_node", "-r", f"__ns:={ns}")
    out = tmp_path / "evo"
    evo = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=200",
        "-p",
        "population:=4",
        "-p",
        "steps:=60",
        "-p",
        f"out_dir:={out}",
        name="evo",
    )
    wait_for(lambda: generations_written(out) >= 2, 120, "two finished generations")
    evo.send_signal(signal.SIGINT)
    assert evo.wait(30) == 130
    log = Path(evo.log).read_text()
    done = generations_written(out)
    assert f"interrupted after generation {done - 1} ({done} of 200 finished)" in log
    assert "Traceback" not in log and "crashed" not in log and "done:" not in log


def _before_the_entry(sig: int, rc: int, text: str) -> bool:
    """Whether a signal ended the process before its console script's first line held the
    signals (`<package>/entry.py`): the interpreter still starting or importing the entry. What
    Python itself does then: SIGTERM kills it silently (rc -15); Ctrl-C prints a
    KeyboardInterrupt traceback of the start-up imports (rc -2 or 1; seen at 0.06-0.25 s on a
    loaded machine). Never a frame of a node: the first line of every entry holds the signals,
    and rclpy's start-up and the node's build come later."""
    if sig == signal.SIGTERM:
        return rc == -signal.SIGTERM and text == ""
    frames = [line for line in text.splitlines() if line.lstrip().startswith('File "')]
    return (
        rc in (-signal.SIGINT, 1)
        and text.rstrip().endswith("KeyboardInterrupt")
        and not any("node.py" in f or "rclpy" in f for f in frames)
    )


def _stacks_of(p: subprocess.Popen, log: Path) -> str:
    """A process that did not end: its threads' native stacks (gdb, when installed) and Python
    stacks (faulthandler on SIGABRT, enabled by PYTHONFAULTHANDLER), for the failure message."""
    native = ""
    try:
        native = subprocess.run(
            ["gdb", "-p", str(p.pid), "-batch", "-ex", "thread apply all bt"],
            capture_output=True,
            text=True,
            timeout=60,
        ).stdout[-6000:]
    except (OSError, subprocess.TimeoutExpired):
        pass
    p.send_signal(signal.SIGABRT)
    try:
        p.wait(10)
    except subprocess.TimeoutExpired:
        pass
    return f"log:\n{log.read_text()[-6000:]}\nnative stacks:\n{native}"


@pytest.mark.parametrize("exe", ["fluid_sim_node", "controller_node", "evolution_node"])
def test_a_signal_at_any_moment_of_a_nodes_life_ends_it_cleanly(exe, tmp_path):
    """Ctrl-C and SIGTERM at moments drawn from 0.05 to 2 s after the start (imports, rclpy's
    start-up, the node's build, spinning): exit 0 for the simulator and controller, 130 / 143
    for the evolution node (its run was cut short), never a traceback or an abort, and never
    the stop deadline's line (`fluidfish.lifecycle.stop_within`: something held the process
    up). Half of the moments fall in 0.25-0.75 s, where the node's build ends and its executor
    is made (a signal there left "failed to create guard_condition" tracebacks, 7 in 40 under
    load). A process still alive 20 s after its signal fails with its threads' stacks."""
    import random

    rng = random.Random(f"signals-{exe}")
    env = dict(os.environ, PYTHONFAULTHANDLER="1")
    for k in range(12):
        sig = (signal.SIGINT, signal.SIGTERM)[k % 2]
        delay = rng.uniform(0.05, 2.0) if k < 6 else rng.uniform(0.25, 0.75)
        log = tmp_path / f"{k}.log"
        p = subprocess.Popen(
            [str(Path(sys.prefix) / "bin" / exe)],
            stdout=open(log, "w"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env=env,
        )
        try:
            time.sleep(delay)
            p.send_signal(sig)
            try:
                rc = p.wait(20)
            except subprocess.TimeoutExpired:
                pytest.fail(
                    f"{exe} alive 20 s after {sig!r} at {delay:.2f} s; {_stacks_of(p, log)}"
                )
        finally:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
        text = log.read_text()
        want = 0 if exe != "evolution_node" else (130 if sig == signal.SIGINT else 143)
        if _before_the_entry(sig, rc, text):
            continue  # nothing of the node had started
        assert rc == want and "Traceback" not in text and "terminate called" not in text, (
            k,
            sig,
            delay,
            rc,
            text,
        )
        if "still stopping" in text:  # pytest.fail keeps the whole text: every thread's stack
            pytest.fail(f"{exe} held up after {sig!r} at {delay:.2f} s (k = {k}):\n{text}")


def test_a_process_held_up_after_a_stop_is_ended_by_the_deadline_with_its_stacks(tmp_path):
    """stop_within: a process whose exit waits on a thread that never leaves (what a middleware
    stuck in its shutdown looks like) is gone after the deadline, with the given exit code, one
    line saying so and every thread's stack."""
    script = (
        "import threading, time\n"
        "from fluidfish.lifecycle import stop_within\n"
        "def stuck():\n"
        "    while True:\n"
        "        time.sleep(0.05)\n"
        "threading.Thread(target=stuck, name='stuck').start()\n"
        "stop_within(0.5, 7, 'demo_node')\n"
        "stop_within(60.0, 3, 'demo_node')  # a second call changes nothing\n"
    )
    t = time.monotonic()
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert p.returncode == 7 and time.monotonic() - t < 30
    first = p.stderr.splitlines()[0]
    assert first.startswith("demo_node: still stopping 0.5 s after the signal; exiting now")
    assert "in stuck" in p.stderr  # the stuck thread's stack


def _hint(err: str) -> list[str]:
    """The command an interrupted `fluidfish evolve` prints to continue with."""
    import re
    import shlex

    m = re.search(r"\(continue with: ([^)]*)\)", err)
    assert m, err
    return shlex.split(m.group(1))


def test_every_printed_hint_works_as_printed(tmp_path):
    """The resume hint of a run with a bag (every `make demo`), run exactly as printed, from
    the directory the user was in, continues the run to its end; the done line's command to
    watch the best swim works as printed; Ctrl-C before the first generation says nothing was
    written and leaves nothing."""
    out, bag = tmp_path / "run", tmp_path / "run" / "bag"
    cmd = [
        str(FLUIDFISH),
        "evolve",
        "--generations",
        "40",
        "--population",
        "4",
        "--steps",
        "20",
        "--out",
        str(out),
        "--bag",
        str(bag),
    ]
    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        wait_for(lambda: generations_written(out) >= 2, 120, "two finished generations")
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    again = subprocess.run(_hint(err), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert generations_written(out) == 40
    watch = again.stdout.strip().splitlines()[-1].split("Watch the best swim: ")[1]
    import shlex

    shown = subprocess.run(shlex.split(watch), capture_output=True, text=True, timeout=120)
    assert shown.returncode == 0, shown.stderr
    assert (out / "best.gif").stat().st_size > 0

    early = tmp_path / "early"
    p = subprocess.Popen(
        cmd[:-4] + ["--out", str(early)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        wait_for(lambda: len(children_of(p.pid)) == 3, 60, "the three nodes started")
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    if generations_written(early) == 0:  # (a fast machine may have finished one already)
        assert "interrupted before its first generation finished" in err, err
        assert "nothing was written" in err and not early.exists()
