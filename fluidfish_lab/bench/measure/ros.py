"""`make bench`, section 3 (`fluidfish bench --ros`): the three nodes against the same run
in-process, the lockstep against the transport floor, worker pairs, sim time; the traced
breakdown."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .physics import two_core_ceiling


def through_ros(
    generations: int,
    workers: int = 1,
    sim_time: bool = False,
    engine: str = "pybullet",
    trace_dir: str | None = None,
) -> float | None:
    """Seconds per generation through the node processes, `workers` sim/controller pairs, from
    the evolution node's log: the time between its lines for generation 1 and the last
    (generation 0 also holds the start-up); sim_time: every node with use_sim_time true;
    trace_dir: the nodes record their trace points there (`fluidfish.trace`)."""
    from fluidfish.domain import claim_domain

    domain, lock = claim_domain(210, 20)  # held until this function returns
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.pop("FLUIDFISH_TRACE", None)
    if trace_dir is not None:
        env["FLUIDFISH_TRACE"] = trace_dir
    with tempfile.TemporaryDirectory() as tmp:
        extra = []
        if sim_time:
            Path(tmp, "sim_time.yaml").write_text(
                "/**:\n  ros__parameters:\n    use_sim_time: true\n"
            )
            extra = ["--params-file", f"{tmp}/sim_time.yaml"]
        p = subprocess.run(
            [
                str(Path(sys.prefix) / "bin" / "fluidfish"),
                "evolve",
                "--generations",
                str(generations),
                "--population",
                "30",
                "--workers",
                str(workers),
                "--engine",
                engine,
                "--out",
                f"{tmp}/run",
                *extra,
            ],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
    stamps = [float(t) for t in re.findall(GENERATION_LINE, p.stdout + p.stderr)]
    return (stamps[-1] - stamps[0]) / (len(stamps) - 1) if len(stamps) >= 2 else None


#: The evolution node's line for each generation (`generation 3 (4 of 6): best ...`), its stamp.
GENERATION_LINE = r"\[(\d+\.\d+)\] \[evolution\]: generation \d+ \(\d+ of \d+\)"


def lockstep_breakdown(generations: int = 6, engine: str = "pybullet"):
    """The trace points of a run through the nodes (one pair), its per-step breakdown, and the
    in-process per-step time of the same run: (Breakdown, s per generation through the nodes,
    s per generation in-process, its CPU s per generation); None, said in one line, when the run
    or its traces failed."""
    from fluidfish_lab.bench.breakdown import read

    with tempfile.TemporaryDirectory() as tmp:
        nodes = through_ros(generations, engine=engine, trace_dir=tmp)
        if nodes is None:
            return None
        try:
            bd = read(tmp, steps=300)
        except ValueError as exc:  # a node that did not exit cleanly wrote no trace
            print(f"   {engine}: the traces cannot be read: {exc}", flush=True)
            return None
    cpu: list = []
    return bd, nodes, in_process(generations, engine, cpu), cpu[0]


def breakdown_rows(generations: int = 6) -> int:
    """Print the per-step breakdown of the lockstep on both engines (`fluidfish bench
    --lockstep-breakdown`)."""
    for engine in ("pybullet", "mujoco"):
        got = lockstep_breakdown(generations, engine)
        if got is None:
            print(f"   {engine}: the run through the nodes failed; see `fluidfish evolve`")
            return 1
        bd, nodes, inproc, inproc_cpu = got
        step = bd.steps / bd.episodes
        print(
            f"   {engine}, 30 fish, {bd.episodes} episodes of {step:.0f} steps traced: a "
            f"generation {nodes:.3f} s through the nodes, {inproc:.3f} s in-process "
            f"({nodes / inproc:.2f}x)"
        )
        total = sum(bd.per_step.values()) + bd.other
        for what, s in bd.rows():
            print(f"     {what:<50} {s * 1e6:8.1f} us  {s / total:6.1%}")
        print(f"     {'out of order (resends, idle drain)':<50} {bd.other * 1e6:8.1f} us")
        print(
            f"     = {total * 1e6:.1f} us a step: the work (networks + physics) "
            f"{bd.work * 1e6:.1f} us (in-process {1e6 * inproc / 300:.1f} us), what the "
            f"lockstep adds {bd.added * 1e6:.1f} us; between episodes "
            f"{bd.between_episodes * 1e3:.1f} ms ({bd.between_episodes / step * 1e6:.1f} us a "
            "step)"
        )
        wall, cpu = bd.physics
        print(
            f"     the physics step in the node: {wall * 1e6:.1f} us a step, its thread's CPU "
            f"{cpu * 1e6:.1f} us ({cpu / wall:.0%}); in-process a whole step (networks and "
            f"physics) {1e6 * inproc / 300:.1f} us, its CPU {1e6 * inproc_cpu / 300:.1f} us: "
            "CPU near the wall time means the node's physics ran, not waited"
        )
        for what, s in sorted(bd.between.items(), key=lambda kv: -kv[1])[:6]:
            print(f"       between episodes: {what:<45} {s * 1e3:6.2f} ms")
        for role, c in bd.cpu.items():
            threads = sorted(c["threads"].items(), key=lambda kv: -kv[1])[:4]
            print(
                f"     {role}: CPU {c['cpu_s'] / bd.steps * 1e6:.1f} us a step, "
                f"{(c['voluntary'] + c['involuntary']) / bd.steps:.2f} context switches a step "
                f"({c['involuntary'] / bd.steps:.2f} involuntary); garbage collection "
                f"{c['gc'][2] / bd.steps * 1e6:.1f} us a step ({c['gc'][0]:.0f} collections, "
                f"{c['gc'][1]:.0f} full); busiest live threads: "
                + ", ".join(f"{n} {t:.2f} s" for n, t in threads)
            )
    return 0


def in_process(generations: int, engine: str = "pybullet", cpu: list | None = None) -> float:
    """Seconds per generation of the same run as `through_ros` (defaults, seed 1, 30 genomes: the
    same genomes every generation), evolved in-process, its results written to a folder as the
    evolution node writes them (two fsyncs a generation); generation 0 left out as there. cpu:
    a list that gets this thread's CPU seconds per generation too (the run is on it)."""
    from dataclasses import asdict

    from evolution_node.config import EvolutionConfig
    from evolution_node.inprocess import evolve
    from evolution_node.results import ResultsWriter

    config = EvolutionConfig(generations=generations, population=30, seed=1, engine=engine)
    times, cpus = [], []

    def stamp(_generation) -> None:
        times.append(time.perf_counter())
        cpus.append(time.thread_time())

    with tempfile.TemporaryDirectory() as tmp:
        results = ResultsWriter(Path(tmp) / "run", config.joints, asdict(config))
        try:
            evolve(config, [results, stamp])
        finally:
            results.close()
    if cpu is not None:
        cpu.append((cpus[-1] - cpus[0]) / (len(cpus) - 1))
    return (times[-1] - times[0]) / (len(times) - 1)


def nodes_vs_in_process(generations: int, pairs: int, engine: str) -> list[tuple[float, float]]:
    """(through the nodes, in-process) seconds per generation, `pairs` times side by side, the
    order alternating (the machine's speed drifts over minutes)."""
    out = []
    for k in range(pairs):
        if k % 2:
            b = through_ros(generations, engine=engine)
            a = in_process(generations, engine)
        else:
            a = in_process(generations, engine)
            b = through_ros(generations, engine=engine)
        if b is not None:
            out.append((b, a))
    return out


def ping_pong(count: int, mode: str = "") -> float | None:
    """Median round trip (s) of a bare rclpy ping-pong of lockstep-sized messages, two processes.
    mode "": both ends spin rclpy executors; "raw": both take with a wait set and no executor;
    "cdr": that, and the messages go as CDR bytes (fluidfish.cdr): the lockstep's own path."""
    from fluidfish.domain import claim_domain

    domain, lock = claim_domain(210, 20)  # held until this function returns
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    mod = [sys.executable, "-m", "fluidfish_lab.bench.pingpong.node"]
    suffix = f"-{mode}" if mode else ""
    echo = subprocess.Popen(
        mod + [f"echo{suffix}"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        p = subprocess.run(
            mod + [f"ping{suffix}", str(count), "30", "2"],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        lines = p.stdout.strip().splitlines()
        try:
            return float(lines[-1])
        except (IndexError, ValueError):
            return None
    finally:
        echo.terminate()
        echo.wait(10)


def _met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def ros_rows(quick: bool = False) -> int:
    """Section 3 of `make bench` (`fluidfish bench --ros`): the ROS path against its goals
    (issue 25), each ratio the median of pairs measured side by side, in alternating order."""
    print(
        "\n3. through the three nodes, against the same run in-process (the same genomes every "
        "generation), pairs side by side in alternating order:",
        flush=True,
    )
    generations = 4 if quick else 6
    overhead, ratio = {}, {}
    for engine, count in (("pybullet", 3 if quick else 5), ("mujoco", 3)):
        pairs = nodes_vs_in_process(generations, count, engine)
        if not pairs:
            print(
                f"   {engine}: the run through the nodes failed; see `fluidfish evolve` for the "
                "error"
            )
            return 1
        ratios = sorted(b / a for b, a in pairs)
        ratio[engine] = ratios[len(ratios) // 2]
        overhead[engine] = float(np.median([(b - a) / 300 for b, a in pairs]))
        goal = (
            f" (goal <= 1.25x: {_met(ratio[engine] <= 1.25)})"
            if engine == "pybullet"
            else " (reported: the physics is fast, so the lockstep's share shows)"
        )
        print(
            f"   {engine}: a generation "
            + ", ".join(f"{b:.3f} / {a:.3f} s" for b, a in pairs)
            + f" = median {ratio[engine]:.2f}x{goal}; what the nodes add: "
            f"{1e3 * overhead[engine]:.3f} ms a step",
            flush=True,
        )
    got = lockstep_breakdown(generations, "mujoco")
    messages = None
    if got is not None:
        bd = got[0]
        gap = bd.between_episodes / (bd.steps / bd.episodes)  # per step
        total = sum(bd.per_step.values()) + bd.other + gap
        comm = total - bd.work
        messages = comm - gap - bd.other
        print(
            f"   the lockstep's share of a generation through the nodes on MuJoCo (traced, "
            f"`fluidfish bench --lockstep-breakdown`): {comm / total:.0%} "
            f"({comm * 1e6:.0f} us of {total * 1e6:.0f} us a step: the messages "
            f"{messages * 1e6:.0f} us, between episodes {gap * 1e6:.0f} us, out of order "
            f"{bd.other * 1e6:.0f} us)",
            flush=True,
        )
    one, two = through_ros(generations), through_ros(generations, workers=2)
    cz = two_core_ceiling(3, "pybullet")
    if one is not None and two is not None:
        ceiling = 2 * cz["alone"] / cz["both"]
        print(
            f"   2 worker pairs vs 1 (30 fish, 300 steps, pybullet): {one:.3f} s / {two:.3f} s "
            f"per generation = {one / two:.2f}x (goal >= 1.5x: {_met(one / two >= 1.5)}); "
            f"this machine's 2-core ceiling (two evaluators at once vs one alone) "
            f"{ceiling:.2f}x, so {one / two / ceiling:.0%} of it"
            + (
                " (a ceiling above 2x: the machine's speed moved under the measurement)"
                if ceiling > 2
                else ""
            ),
            flush=True,
        )
    pairs = [
        (through_ros(3, sim_time=False), through_ros(3, sim_time=True))
        for _ in range(2 if quick else 3)
    ]
    pairs = [(a, b) for a, b in pairs if a and b]
    if pairs:
        ratios = sorted(b / a for a, b in pairs)
        print(
            f"   use_sim_time true on every node vs false, {len(pairs)} alternating pairs of "
            "3-generation runs: "
            f"median {ratios[len(ratios) // 2]:.2f}x (each: "
            f"{', '.join(f'{r:.2f}' for r in ratios)}; goal <= 1.2x)",
            flush=True,
        )
    count = 1000 if quick else 3000
    rt, waitset, floor = (ping_pong(count, mode) for mode in ("", "raw", "cdr"))
    if rt is not None and waitset is not None and floor is not None:
        step = overhead["mujoco"]
        print(
            f"   bare rclpy ping-pong of the lockstep's messages (30 x 2 joints), round trip: "
            f"executors at both ends {rt * 1e3:.3f} ms, wait sets {waitset * 1e3:.3f} ms, wait "
            f"sets and CDR bytes (the lockstep's own path: rclpy's transport floor here) "
            f"{floor * 1e3:.3f} ms",
            flush=True,
        )
        print(
            f"   the lockstep's added time per step (mujoco, through the nodes minus in-process, "
            f"per step) {step * 1e3:.3f} ms = {step / floor:.2f}x the floor (goal <= 2x: "
            f"{_met(step <= 2 * floor)})"
            + (
                f"; its messages alone (traced) {messages * 1e3:.3f} ms = {messages / floor:.2f}x"
                if messages is not None
                else ""
            ),
            flush=True,
        )
    return 0
