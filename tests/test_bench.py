"""`make bench`'s own parts: the lockstep's trace points and their breakdown (fluidfish.trace,
fluidfish_lab/bench/breakdown.py), on a trace written by hand and on the nodes' own, and the
bench reading a real run's generation times (no timing is asserted: only what is counted)."""

from __future__ import annotations

import numpy as np
import pytest

from fluidfish import trace
from fluidfish_lab.bench.breakdown import SEGMENT_NAMES, read

#: us of each segment, by the point that opens it (the chain's order, fluidfish.trace.POINTS).
HAND = [10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 5]
SIM_POINTS = {0, 1, 7, 8, 9, 10}


def _hand_trace(tmp_path, episodes: int, steps: int, gap_us: int) -> int:
    """Write a simulator's and a controller's trace of `episodes` x `steps` lockstep steps,
    each segment HAND us long and `gap_us` between two episodes; the traced span in ns."""
    sim, ctl, t = ([], [], []), ([], [], []), 0
    cpu = 0  # the thread's CPU: 80 % of each segment's wall time
    for e in range(episodes):
        if e:
            t += gap_us * 1000 - HAND[10] * 1000  # the gap replaces the last step's bookkeeping
        for _s in range(steps):
            for code, us in enumerate(HAND):
                side = sim if code in SIM_POINTS else ctl
                side[0].append(code)
                side[1].append(t)
                side[2].append(cpu)
                t += us * 1000
                cpu += us * 800
    span = t - HAND[10] * 1000  # the last point is the last "sim stepped"
    for role, (points, times, cpu_times) in (("simulator", sim), ("controller", ctl)):
        np.savez(
            tmp_path / f"{role}-1.npz",
            points=np.array(points, dtype=np.int8),
            times=np.array(times, dtype=np.int64),
            cpu_times=np.array(cpu_times, dtype=np.int64),
            usage=np.array([1.0, 0.5, 10.0, 2.0]),
            thread_names=np.array(["main"]),
            thread_cpu=np.array([1.5]),
            gc=np.array([3.0, 1.0, 0.002]),
        )
    return span


def test_the_breakdown_of_a_hand_made_trace_is_its_segments(tmp_path):
    span = _hand_trace(tmp_path, episodes=3, steps=4, gap_us=2000)
    bd = read(tmp_path, steps=4)
    assert (bd.steps, bd.episodes) == (12, 3)
    for code, name in enumerate(trace.POINTS[:-1]):
        assert bd.per_step[name] == pytest.approx(HAND[code] * 1e-6, rel=1e-9), name
    # "sim stepped" opens the bookkeeping to the next state: 3 of the 4 steps of each episode
    # have a next state in it.
    assert bd.per_step["sim stepped"] == pytest.approx(5e-6 * 9 / 12, rel=1e-9)
    assert bd.between_episodes == pytest.approx(2e-3, rel=1e-9)
    assert bd.between == {"sim stepped -> sim publishes": pytest.approx(2e-3, rel=1e-9)}
    assert bd.other == 0.0
    assert bd.work == pytest.approx((50 + 100) * 1e-6, rel=1e-9)  # networks, physics
    assert bd.physics == pytest.approx((100e-6, 80e-6), rel=1e-9)  # its wall and CPU a step
    # Everything traced is accounted for, once.
    total = sum(bd.per_step.values()) * bd.steps + bd.between_episodes * 2 + bd.other * bd.steps
    assert total == pytest.approx(span * 1e-9, rel=1e-9)
    assert bd.cpu["simulator"]["gc"] == [3.0, 1.0, 0.002]
    assert [what for what, _ in bd.rows()] == [SEGMENT_NAMES[p] for p in trace.POINTS]


def test_a_trace_of_another_shape_is_refused_in_one_line(tmp_path):
    _hand_trace(tmp_path, episodes=1, steps=2, gap_us=0)
    (tmp_path / "controller-1.npz").rename(tmp_path / "controller-7.npz.old")
    with pytest.raises(ValueError, match="expected one controller trace, found 0"):
        read(tmp_path, steps=2)


def test_the_nodes_trace_every_step_of_a_real_run_and_the_bench_reads_its_times(tmp_path):
    """Two generations through the three node processes (fluidfish evolve, MuJoCo) with
    FLUIDFISH_TRACE: the bench reads the seconds per generation from the evolution node's log,
    and the breakdown finds every step of both episodes, in the chain's order."""
    from fluidfish_lab.bench.measure import through_ros

    seconds = through_ros(2, engine="mujoco", trace_dir=str(tmp_path))
    assert seconds is not None and seconds > 0  # the log's generation lines were found
    files = sorted(p.name.rsplit("-", 1)[0] for p in tmp_path.glob("*.npz"))
    assert files == ["controller", "evolution", "simulator"]
    bd = read(tmp_path, steps=300)
    assert (bd.steps, bd.episodes) == (600, 2)
    with np.load(next(tmp_path.glob("controller-*.npz"))) as z:
        computed = int((z["points"] == trace.CTL_COMPUTED).sum())
        assert z["usage"][2] > 0  # the controller waited (voluntary switches) for its states
    assert computed == 600  # one command computed per state, none twice
    assert all(bd.per_step[name] > 0 for name in trace.POINTS), bd.per_step
    # Every point of the protocol between two episodes lies in the gap, in an order that
    # varies, except the goal's acceptance: it races the simulator's start, and its answer can
    # reach the evolution node after the first state went out. It is recorded once an episode.
    passed = {name for key in bd.between for name in key.split(" -> ")}
    assert passed >= set(trace.EPISODE_POINTS) - {"evo goal accepted"}, bd.between
    with np.load(next(tmp_path.glob("evolution-*.npz"))) as z:
        assert int((z["points"] == trace.EVO_GOAL_ACCEPTED).sum()) == 2
    assert bd.between_episodes == pytest.approx(sum(bd.between.values()), rel=1e-9)
    # The physics thread's CPU in its step is a CPU time: positive, never above the wall time.
    assert 0 < bd.physics[1] <= bd.physics[0] * (1 + 1e-6)


def test_the_bench_record_holds_the_report_as_printed_under_its_machine(tmp_path):
    """docs/bench.md: the printed report byte for byte inside, with when, how long, the command,
    the commit and the machine above it."""
    import calendar
    from pathlib import Path

    from fluidfish_lab.bench.record import Tee, machine, render

    class Sink:
        def __init__(self):
            self.got = []

        def write(self, text):
            self.got.append(text)
            return len(text)

        def flush(self):
            pass

    sink = Sink()
    tee = Tee(sink)
    tee.write("1. physics: 1.50x (goal <= 1.5x)\n")
    tee.write("   batch  30: 7136\n")
    assert "".join(sink.got) == tee.text  # the terminal gets it as it goes
    facts = machine(Path(__file__).resolve().parents[1])
    assert facts["cores"] >= 1 and facts["commit"] != ""
    started = calendar.timegm((2026, 12, 24, 12, 0, 0))
    text = render(tee.text, facts, "fluidfish bench --quick", started, started + 61)
    assert "| when | 2026-12-24 12:00 UTC, 61 s |" in text
    assert "| command | `fluidfish bench --quick` |" in text
    assert f"{facts['cores']} cores" in text
    block = text.split("```text\n", 1)[1].split("\n```", 1)[0]
    assert block + "\n" == tee.text


def test_a_record_without_its_folder_is_refused_before_the_bench_runs(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    p = subprocess.run(
        [
            str(Path(sys.prefix) / "bin" / "fluidfish"),
            "bench",
            "--record",
            str(tmp_path / "no/b.md"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and p.stderr.strip().splitlines() == [
        f"fluidfish bench: error: --record {tmp_path / 'no/b.md'}: no folder {tmp_path / 'no'} "
        "to write it in"
    ]


def test_an_atomic_write_that_the_disk_refuses_leaves_the_old_file_and_nothing_aside(tmp_path):
    from fluidfish.files import aside, atomic_json, atomic_write

    path = tmp_path / "state.json"
    atomic_json(path, {"a": 1})
    assert path.read_text() == '{"a": 1}'
    atomic_write(path, b"\x00\x01")
    assert path.read_bytes() == b"\x00\x01"
    (tmp_path / "dir").mkdir()
    with pytest.raises(OSError):
        atomic_write(tmp_path / "dir", "x")  # a folder cannot be replaced by a file
    assert (tmp_path / "dir").is_dir() and not aside(tmp_path / "dir").exists()
    # A write the disk refuses midway (here: the aside path is taken by a folder, as a full or
    # read-only disk refuses the open): the error reaches the caller, the old file is intact.
    aside(path).mkdir()
    with pytest.raises(OSError):
        atomic_write(path, "new")
    assert path.read_bytes() == b"\x00\x01"
