"""`make bench`: speed as ratios measured side by side in one run (absolute times drift here).

1. Physics: fish-steps per second per core, with fluid forces and motors, at batch 1, 30, 100;
   the same without fluid forces (bare PyBullet with motors); MuJoCo's Swimmer (Gymnasium's
   swimmer.xml, raw mj_step) as the peer.
2. The in-process evaluator: generations per second (population 30, 300 steps) and the share of
   the time spent in the network, the fluid forces and PyBullet.
3. Through ROS: one generation (30 fish, 300 steps) through the three node processes next to
   the in-process evaluator.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _rate(fn, steps: int, repeats: int) -> float:
    """Best-of-`repeats` calls per second of fn() over `steps` calls."""
    best = 0.0
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(steps):
            fn()
        best = max(best, steps / (time.perf_counter() - t))
    return best


def physics(repeats: int) -> dict:
    from fluid_sim_node import FishWorld, SimConfig

    out = {}
    targets_of = lambda N: np.tile([[0.3, -0.3]], (N, 1))
    for N in (1, 30, 100):
        steps = max(60, 3000 // N)
        for fluid in (True, False):
            with FishWorld(SimConfig(batch_size=N)) as w:
                tg = targets_of(N)
                r = _rate(lambda: w.step(tg, fluid=fluid), steps, repeats) * N
            out[(N, fluid)] = r
    try:
        import mujoco
        import gymnasium
        xml = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "swimmer.xml"
        model = mujoco.MjModel.from_xml_path(str(xml))
        data = mujoco.MjData(model)
        data.ctrl[:] = 0.5
        out["mujoco"] = _rate(lambda: mujoco.mj_step(model, data), 20000, repeats)
    except ImportError as exc:
        out["mujoco"] = None
        print(f"  (MuJoCo peer not measured: {exc}; `make setup` installs it)")
    return out


def evaluator_profile(repeats: int) -> dict:
    from controller_node import GenomeLayout, Network
    from evolution_node import Evaluator
    from fluid_sim_node import SimConfig

    layout = GenomeLayout(2)
    genomes = layout.random(np.random.default_rng(0), 30)
    with Evaluator(SimConfig(batch_size=30), steps=300) as ev:
        best = min(_timed(lambda: ev.evaluate(genomes)) for _ in range(repeats))
        # Shares: time each part of the same loop.
        w, net = ev.world, Network(2, genomes)
        t_net = t_fluid = t_engine = 0.0
        w.reset()
        drag_forces = w._drag.forces
        fluid_time = [0.0]

        def timed_forces(*a):
            t = time.perf_counter()
            r = drag_forces(*a)
            fluid_time[0] += time.perf_counter() - t
            return r
        w._drag.forces = timed_forces
        t0 = time.perf_counter()
        for _ in range(300):
            t = time.perf_counter()
            tg = net.targets(w.joint_angles(), w.joint_velocities())
            t_net += time.perf_counter() - t
            w.step(tg)
        total = time.perf_counter() - t0
        w._drag.forces = drag_forces
        t_fluid = fluid_time[0]
        t_engine = total - t_net - t_fluid
    return {"gen_per_s": 1.0 / best, "gen_s": best, "net": t_net / total, "fluid": t_fluid / total,
            "engine": t_engine / total}


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def through_ros(generations: int) -> float | None:
    """Seconds per generation through the three node processes (from the evolution node's log)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 50), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run([str(Path(sys.prefix) / "bin" / "fluidfish"), "evolve", "--generations", str(generations),
                            "--population", "30", "--out", f"{tmp}/run"], env=env, capture_output=True,
                           text=True, timeout=600)
    found = re.findall(r"\(([\d.]+) s/gen", p.stdout + p.stderr)
    return float(found[-1]) if found else None


def ping_pong(count: int) -> float | None:
    """Median round trip (s) of a bare rclpy ping-pong of lockstep-sized messages, two processes."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(100 + os.getpid() % 50), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    mod = [sys.executable, "-m", "evolution_node.pingpong.node"]
    echo = subprocess.Popen(mod + ["echo"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        p = subprocess.run(mod + ["ping", str(count), "30", "2"], env=env, capture_output=True, text=True, timeout=300)
        lines = p.stdout.strip().splitlines()
        try:
            return float(lines[-1])
        except (IndexError, ValueError):
            return None
    finally:
        echo.terminate()
        echo.wait(10)


def main(quick: bool = False) -> int:
    repeats = 2 if quick else 3
    print("fluidfish bench: ratios are measured side by side in this run; absolute rates drift.\n")
    ph = physics(repeats)
    print("1. physics (paper drag model, motors on), fish-steps per second per core:")
    for N in (1, 30, 100):
        print(f"   batch {N:>3}: with fluid {ph[(N, True)]:>9.0f}   bare PyBullet + motors {ph[(N, False)]:>9.0f}"
              f"   fluid overhead {ph[(N, False)] / ph[(N, True)]:.2f}x (goal <= 1.5x)")
    if ph["mujoco"]:
        print(f"   MuJoCo Swimmer raw mj_step: {ph['mujoco']:.0f} steps/s; "
              f"our batch-30 rate / MuJoCo = {ph[(30, True)] / ph['mujoco']:.2f}x (goal >= 1.0x)")
    ev = evaluator_profile(repeats)
    print(f"\n2. in-process evaluator (30 fish, 300 steps): {ev['gen_per_s']:.2f} generations/s "
          f"({ev['gen_s']:.3f} s/gen); time shares: network {ev['net']:.0%}, fluid forces {ev['fluid']:.0%}, "
          f"PyBullet and state I/O {ev['engine']:.0%}")
    ros = through_ros(3 if quick else 5)
    if ros is None:
        print("\n3. through ROS: the run failed; see `fluidfish evolve` for the error")
    else:
        print(f"\n3. one generation through the three nodes: {ros:.3f} s vs in-process {ev['gen_s']:.3f} s "
              f"= {ros / ev['gen_s']:.2f}x (goal <= 2.0x)")
        rt = ping_pong(1000 if quick else 3000)
        if rt is not None:
            # The protocol's cost per step: what a step through ROS adds over computing it in-process.
            step = (ros - ev["gen_s"]) / 300
            print(f"   lockstep cost per step {step * 1e3:.3f} ms vs bare rclpy ping-pong (30 x 2 joints) "
                  f"{rt * 1e3:.3f} ms = {step / rt:.2f}x (goal <= 1.2x)")
    return 0


if __name__ == "__main__":
    sys.exit(main("--quick" in sys.argv))
