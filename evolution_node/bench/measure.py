"""`make bench`: speed as ratios measured side by side in one run (absolute times drift here).

1. Physics: fish-steps per second per core, with fluid forces and motors, at batch 1, 30, 100;
   the same without fluid forces (bare PyBullet with motors); MuJoCo's Swimmer (Gymnasium's
   swimmer.xml, raw mj_step) as the peer.
2. The in-process evaluator: generations per second (population 30, 300 steps) and the share of
   the time spent in the network, the fluid forces and PyBullet; what two processes can get
   out of this machine's two cores at all (two evaluators at once against one alone).
3. Through ROS: one generation (30 fish, 300 steps) through the three node processes next to
   the in-process evaluator.
4. The same fish in MuJoCo with its own fluid model, at the time step whose vacuum drift is
   within 2 % of what the fish swims: simulated fish-seconds per wall-second per core, side by
   side with ours at the default substeps; and the projected wall time of the paper's grid.

`fluidfish bench --substeps-table` prints instead the table the default substeps were chosen
from: for the best sine gait of each of the paper's fluids, the swimming distance, the
vacuum drift of the same gait and the cost, against the substeps, with and without the
centre-of-mass law.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from evolution_node.analysis.gaits import SWEEP, best_sine_gaits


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
    """Fish-steps per second: (N, fluid) for PyBullet, ("mujoco world", N) for the MuJoCo world."""
    from fluid_sim_node import SimConfig, open_world

    out = {}

    def targets_of(N):
        return np.tile([[0.3, -0.3]], (N, 1))

    for N in (1, 30, 100):
        steps = max(60, 3000 // N)
        for fluid in (True, False):
            with open_world(SimConfig(batch_size=N)) as w:
                tg = targets_of(N)
                r = (
                    _rate(lambda w=w, tg=tg, fluid=fluid: w.step(tg, fluid=fluid), steps, repeats)
                    * N
                )
            out[(N, fluid)] = r
        with open_world(SimConfig(batch_size=N, engine="mujoco")) as w:
            tg = targets_of(N)
            w.step(tg)  # the compiled kernels load on the first step
            out[("mujoco world", N)] = _rate(lambda w=w, tg=tg: w.step(tg), steps, repeats) * N
    try:
        import gymnasium
        import mujoco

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
    return {
        "gen_per_s": 1.0 / best,
        "gen_s": best,
        "net": t_net / total,
        "fluid": t_fluid / total,
        "engine": t_engine / total,
    }


def engine_ceiling(joints: int, repeats: int) -> dict:
    """Fish control steps (1/60 s, `substeps` engine steps) per second of the MuJoCo world at
    30 fish: MuJoCo's raw stepping of the world's own batch model (`mj_step`, no fluid, no
    servo, no network, called from compiled code: no Python per step) against an evaluator's
    episode of networks with everything (fluid, servo, centre-of-mass law, divergence), each on
    one thread and on two (the batch split into two models of 15, stepped at once)."""
    import threading

    from numba import njit

    from controller_node import GenomeLayout
    from evolution_node import Evaluator
    from fluid_sim_node import SimConfig, open_world
    from fluid_sim_node.kernels import F_STEP
    from fluidfish.native import call2, mujoco_functions

    @njit(nogil=True)
    def raw(fn, m, d, count):  # pragma: no cover - compiled
        for _ in range(count):
            call2(fn, m, d)

    sim = SimConfig(batch_size=30, engine="mujoco", joints=joints)
    fn, engine_steps = int(mujoco_functions()[F_STEP]), 300 * sim.substeps

    def raw_rate(parts: int) -> float:
        worlds = [open_world(replace(sim, batch_size=30 // parts)) for _ in range(parts)]
        raw(fn, worlds[0].model._address, worlds[0].data._address, 1)  # compile
        best = 0.0
        for _ in range(repeats):
            for w in worlds:
                w.reset()
            threads = [
                threading.Thread(
                    target=raw, args=(fn, w.model._address, w.data._address, engine_steps)
                )
                for w in worlds
            ]
            t = time.perf_counter()
            for th in threads:
                th.start()
            for th in threads:
                th.join()
            best = max(best, 30 * 300 / (time.perf_counter() - t))
        for w in worlds:
            w.close()
        return best

    genomes = GenomeLayout(joints).random(np.random.default_rng(0), 30)
    out = {}
    for threads in (1, 2):
        out[("raw", threads)] = raw_rate(threads)
        with Evaluator(sim, steps=300, threads=threads) as ev:
            ev.evaluate(genomes)  # the kernels load
            out[("world", threads)] = (
                30 * 300 / min(_timed(lambda: ev.evaluate(genomes)) for _ in range(repeats))
            )
    return out


#: The fluids `fluid_costs` times beside the default (the robustness study's variants that
#: change how the drag is computed): a label and the SimConfig fields that make it.
FLUID_COSTS = (
    ("skin friction C_f = 0.013 (compiled)", {"skin_friction": 0.013}),
    ("MuJoCo's inertia-box model", {"drag_model": "mujoco-box"}),
    ("added mass C_a = 1", {"added_mass": 1.0}),
)


def fluid_costs(repeats: int) -> tuple[float, list[tuple[str, float]]]:
    """Seconds per generation (30 fish, 300 steps, 2 joints, one thread) of the MuJoCo world's
    evaluator under the default fluid and under each of `FLUID_COSTS`, timed one after the
    other in this run: (default, [(label, its seconds)])."""
    from controller_node import GenomeLayout
    from evolution_node import Evaluator
    from fluid_sim_node import SimConfig

    genomes = GenomeLayout(2).random(np.random.default_rng(0), 30)

    def seconds(**fields) -> float:
        with Evaluator(SimConfig(batch_size=30, engine="mujoco", **fields), steps=300) as ev:
            ev.evaluate(genomes)  # the kernels load
            return min(_timed(lambda: ev.evaluate(genomes)) for _ in range(repeats))

    default = seconds()
    return default, [(label, seconds(**fields)) for label, fields in FLUID_COSTS]


def vector_env_speed(engine: str, repeats: int) -> tuple[float, float]:
    """Fish control steps per second at 30 fish x 300 steps: the Gymnasium vector environment
    (actions given, as a learner's would be) and the in-process evaluator's episode of 30
    networks, on the same fish and engine."""
    import gymnasium as gym

    import fluid_sim_node.gym_env  # noqa: F401  (registers the environment)
    from controller_node import GenomeLayout
    from evolution_node import Evaluator
    from fluid_sim_node import SimConfig

    envs = gym.make_vec(
        "fluidfish/Swim-v0", num_envs=30, vectorization_mode="vector_entry_point", engine=engine
    )
    actions = np.random.default_rng(0).uniform(-1, 1, (300, 30, 2))

    def episode():
        envs.reset(seed=0)
        for a in actions:
            envs.step(a)

    episode()
    vec = 9000 / min(_timed(episode) for _ in range(repeats))
    envs.close()
    genomes = GenomeLayout(2).random(np.random.default_rng(0), 30)
    with Evaluator(SimConfig(batch_size=30, engine=engine), steps=300) as ev:
        ev.evaluate(genomes)
        inproc = 9000 / min(_timed(lambda: ev.evaluate(genomes)) for _ in range(repeats))
    return vec, inproc


def ceiling_rows(repeats: int) -> int:
    """Print the engine-ceiling rows (`fluidfish bench --engine-ceiling`, and section 2 of
    `make bench`)."""
    print(
        "   the MuJoCo world at the engine's ceiling (30 fish; fish control steps of 1/60 s per "
        "second; raw = MuJoCo's mj_step of the same batch model, no fluid, servo or network):",
        flush=True,
    )
    for joints in (2, 5):
        ce = engine_ceiling(joints, repeats)
        one, two = ce[("world", 1)], ce[("world", 2)]
        print(
            f"   {joints} joints: raw {ce[('raw', 1)]:.0f} on 1 core, {ce[('raw', 2)]:.0f} on 2; "
            f"the world with everything {one:.0f} on 1 core, {two:.0f} on 2 = "
            f"{one / ce[('raw', 1)]:.2f}x the raw engine per core (goal >= 0.6x), "
            f"{two / one:.2f}x from the second core (goal >= 1.8x; the raw engine's own: "
            f"{ce[('raw', 2)] / ce[('raw', 1)]:.2f}x)",
            flush=True,
        )
    default, others = fluid_costs(repeats)
    print(
        f"   the fluids' cost (30 fish, 2 joints, 1 core): the default {default:.3f} s a "
        "generation; " + "; ".join(f"{label} {t / default:.2f}x" for label, t in others),
        flush=True,
    )
    return 0


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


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
    from evolution_node.bench.breakdown import read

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
    mod = [sys.executable, "-m", "evolution_node.bench.pingpong.node"]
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


def substeps_table(substeps=(1, 2, 4, 8, 16)) -> int:
    """Print, per fluid of Table 3: its best sine gait's distance, that gait's vacuum drift and
    the cost per control step, against substeps, with and without the centre-of-mass law."""
    from controller_node import Gait
    from evolution_node.evaluator import run_episode
    from fluid_sim_node import PAPER_DENSITIES, SimConfig, open_world

    print(
        "fluidfish bench --substeps-table: 2-joint fish, default limits, 300 steps of 1/60 s; the "
        "best "
        "sine gait of each fluid (sweep of 7 frequencies x 5 phases at 16 substeps). drift = the "
        "centre "
        "of mass's largest excursion under the same gait in vacuum (fluid 1e-6 kg/m^3, no "
        "gravity).\n"
    )
    rows = []
    for rho in PAPER_DENSITIES:
        ref = SimConfig(fluid_density=rho, substeps=16)
        d = best_sine_gaits(ref)
        k = int(np.argmax(d))
        rows.append((rho, SWEEP[k], float(d[k])))
    print("  fluid kg/m^3 | best gait (Hz, phase) | distance at 16 substeps")
    for rho, (f, p), d in rows:
        print(f"  {rho:>12g} | sine:{f:g}:{p:g}            | {d * 1000:.1f} mm")
    print(
        "\n  correction substeps | worst drift / distance | worst |distance - distance@16| / "
        "distance@16 | "
        "s per control step (30 fish)"
    )
    base_cost = None
    for corr in (False, True):
        for S in substeps:
            worst_drift = worst_err = 0.0
            for rho, (f, p), d16 in rows:
                cfg = SimConfig(fluid_density=rho, substeps=S, com_correction=corr)
                with open_world(cfg) as w:
                    dist = float(
                        run_episode(w, Gait("sine", f, p, 30.0, 2, cfg.time_step), 300).distance[0]
                    )
                vac = cfg.with_(fluid_density=1e-6, body_density=rho, gravity=0.0)
                gait = Gait("sine", f, p, 30.0, 2, cfg.time_step)
                with open_world(vac) as w:
                    c0, drift = w.com_position()[0].copy(), 0.0
                    for _ in range(300):
                        w.step(gait.targets())
                        drift = max(drift, float(np.linalg.norm(w.com_position()[0] - c0)))
                worst_drift = max(worst_drift, drift / abs(d16))
                worst_err = max(worst_err, abs(dist - d16) / abs(d16))
            with open_world(SimConfig(substeps=S, com_correction=corr, batch_size=30)) as w:
                tg = np.tile([[0.3, -0.3]], (30, 1))
                cost = 1.0 / _rate(lambda w=w, tg=tg: w.step(tg), 60, 2)
            base_cost = base_cost or cost
            print(
                f"  {'on ' if corr else 'off'}        {S:>8} | {worst_drift:>20.2%} | "
                f"{worst_err:>44.2%} | "
                f"{cost * 1e3:.2f} ms ({cost / base_cost:.1f}x)"
            )
    return 0


def mujoco_peer(repeats: int) -> dict | None:
    """Fish-seconds per wall-second: ours (default substeps, batch 30) and the same fish in MuJoCo
    with its built-in fluid, at the step whose vacuum drift is <= 2 % of the fish's distance."""
    try:
        from fluid_sim_node.referee import MujocoFish
    except ImportError:
        return None
    from controller_node import Gait
    from fluid_sim_node import SimConfig, open_world

    sim = SimConfig()
    gait = Gait("sine", 2.0, 90.0, 30.0, 2, sim.time_step)
    targets = np.array([gait.targets()[0] for _ in range(300)])
    with open_world(sim) as w:
        for row in targets:
            w.step(row[None])
        swim = abs(float(w.forward_displacement()[0]))
    chosen = None
    for per_step in (1, 2, 4, 8, 16, 32, 64):
        vac = MujocoFish(sim, sim.time_step / per_step, fluid="none")
        com = vac.run(targets)
        drift = float(np.linalg.norm(com - com[0], axis=1).max())
        if drift <= 0.02 * swim:
            chosen = (per_step, drift)
            break
    if chosen is None:
        return None
    fish = MujocoFish(sim, sim.time_step / chosen[0], fluid="mujoco", kv=0.1)
    t_mj = min(_timed(lambda: fish.run(targets)) for _ in range(repeats))
    with open_world(sim.with_(batch_size=30)) as w:
        tg = np.tile([[0.3, -0.3]], (30, 1))
        ours_rate = _rate(lambda: w.step(tg), 100, repeats) * 30 * sim.time_step  # fish-s per s
    return {
        "per_step": chosen[0],
        "drift": chosen[1],
        "swim": swim,
        "mujoco": 300 * sim.time_step / t_mj,
        "ours": ours_rate,
    }


def gen_seconds(joints: int, batch: int, repeats: int, engine: str = "pybullet") -> float:
    """Best of `repeats` s/gen of the in-process evaluator (batch fish, 300 steps)."""
    from controller_node import GenomeLayout
    from evolution_node import Evaluator
    from fluid_sim_node import SimConfig

    genomes = GenomeLayout(joints).random(np.random.default_rng(0), batch)
    with Evaluator(SimConfig(joints=joints, batch_size=batch, engine=engine), steps=300) as ev:
        ev.evaluate(genomes[:1].repeat(batch, axis=0))  # warm: compiled kernels, caches
        return min(_timed(lambda: ev.evaluate(genomes)) for _ in range(repeats))


def grid_projection(repeats: int, engine: str = "pybullet") -> dict:
    """Seconds per generation (30 fish, 300 steps) for 2, 3, 5 joints; the paper's grid on 2
    cores."""
    gen_s = {n: gen_seconds(n, 30, repeats, engine) for n in (2, 3, 5)}
    total = 250 * 30 * (6 * gen_s[2] + gen_s[3] + gen_s[5])
    return {"gen_s": gen_s, "grid_h_2cores": total / 2 / 3600}


def two_core_ceiling(repeats: int = 3, engine: str = "pybullet") -> dict:
    """The speed-up two processes can get on this machine at all: s/gen of the in-process
    evaluator alone, and of each of two identical ones run at once (one per core); batch 30,
    and batch 15 alone (what each of 2 worker pairs simulates)."""

    def run(batch: int, copies: int) -> float:
        code = (
            f"from evolution_node.bench.measure import gen_seconds; "
            f"print(gen_seconds(2, {batch}, {repeats}, {engine!r}))"
        )
        procs = [
            subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
            for _ in range(copies)
        ]
        return max(float(p.communicate(timeout=900)[0].strip().splitlines()[-1]) for p in procs)

    return {"alone": run(30, 1), "both": run(30, 2), "half": run(15, 1)}


def _small_experiment(out: str, trials: int, generations: int, engine: str, *how: str):
    """Wall time (s) of a small experiment (water, 2 joints) run `how`, or None if it failed."""
    t = time.perf_counter()
    p = subprocess.run(
        [str(Path(sys.prefix) / "bin" / "fluidfish"), "experiment", "density"]
        + ["--densities", "998.2", "--trials", str(trials), "--generations", str(generations)]
        + ["--engine", engine, "--out", out, *how],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    return time.perf_counter() - t if p.returncode == 0 else None


def experiment_scaling(trials: int = 4, generations: int = 5, engine: str = "pybullet") -> dict:
    """Wall time of the same small experiment (water, 2 joints) with --jobs 1 and --jobs 2."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for jobs in (1, 2):
            out[jobs] = _small_experiment(
                f"{tmp}/j{jobs}", trials, generations, engine, "--jobs", str(jobs)
            )
            if out[jobs] is None:
                return {}
    return out


def cluster_vs_local(pairs: int = 3, trials: int = 4, generations: int = 40) -> list:
    """(local --jobs 2, the same on two single-thread Dask workers) wall times in s, alternating
    pairs; a scheduler and two workers started on 127.0.0.1 for it and stopped after."""
    import signal
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    dask = str(Path(sys.prefix) / "bin" / "dask")
    procs = []
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        try:
            procs.append(
                subprocess.Popen(
                    [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port)]
                    + ["--no-dashboard"],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    start_new_session=True,
                )
            )
            for k in range(2):
                procs.append(
                    subprocess.Popen(
                        [dask, "worker", address, "--nthreads", "1", "--no-nanny"]
                        + ["--no-dashboard", "--name", f"bench{k}"],
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                        start_new_session=True,
                    )
                )
            from distributed import Client

            with Client(address, timeout=60, set_as_default=False) as c:
                c.wait_for_workers(2, timeout=120)
            for k in range(pairs):
                local = _small_experiment(
                    f"{tmp}/l{k}", trials, generations, "mujoco", "--jobs", "2"
                )
                remote = _small_experiment(
                    f"{tmp}/c{k}", trials, generations, "mujoco", "--scheduler", address
                )
                if local is None or remote is None:
                    return []
                out.append((local, remote))
        finally:
            for p in procs:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
    return out


def cluster_rows(pairs: int = 3) -> int:
    """`fluidfish bench --cluster`: two Dask workers against --jobs 2 (issue 23's goal)."""
    rows = cluster_vs_local(pairs)
    if not rows:
        print("   the Dask cluster run failed; see `fluidfish experiment --scheduler`")
        return 1
    ratios = sorted(a / b for a, b in rows)
    print(
        "   experiment trials on two single-thread Dask workers vs --jobs 2 (4 trials x 40 "
        "generations, water, MuJoCo): "
        + ", ".join(f"{a:.1f} s / {b:.1f} s" for a, b in rows)
        + f" = median {ratios[len(ratios) // 2]:.2f}x (goal >= 0.95x)",
        flush=True,
    )
    return 0


def main(quick: bool = False) -> int:
    repeats = 2 if quick else 3
    print("fluidfish bench: ratios are measured side by side in this run; absolute rates drift.\n")
    ph = physics(repeats)
    from fluid_sim_node import SimConfig

    print(
        f"1. physics ({SimConfig.drag_model} drag, {SimConfig.substeps} substeps, motors on), "
        "fish-steps (of 1/60 s) per second per core:"
    )
    for N in (1, 30, 100):
        print(
            f"   batch {N:>3}: with fluid {ph[(N, True)]:>9.0f}   bare PyBullet + motors "
            f"{ph[(N, False)]:>9.0f}"
            f"   fluid overhead {ph[(N, False)] / ph[(N, True)]:.2f}x (goal <= 1.5x)"
        )
    print(
        "   the MuJoCo world (engine mujoco: the same fish, fluid and servo law), fish-steps per "
        "second per core: "
        + ", ".join(
            f"batch {N} {ph[('mujoco world', N)]:.0f} "
            f"({ph[('mujoco world', N)] / ph[(N, True)]:.1f}x PyBullet)"
            for N in (1, 30, 100)
        )
    )
    if ph["mujoco"]:
        print(
            f"   MuJoCo Swimmer raw mj_step (its own 0.01 s step): {ph['mujoco']:.0f} steps/s; "
            f"our batch-30 rate / MuJoCo = {ph[(30, True)] / ph['mujoco']:.2f}x"
        )
    ev = evaluator_profile(repeats)
    print(
        f"\n2. in-process evaluator (30 fish, 300 steps): {ev['gen_per_s']:.2f} generations/s "
        f"({ev['gen_s']:.3f} s/gen); time shares: network {ev['net']:.0%}, fluid forces "
        f"{ev['fluid']:.0%}, "
        f"PyBullet and state I/O {ev['engine']:.0%}"
    )
    peer = mujoco_peer(repeats)
    if peer is None:
        print(
            "\n   (MuJoCo fish peer not measured: MuJoCo missing, or no step met the drift bound)"
        )
    else:
        print(
            f"\n   the same fish in MuJoCo (built-in fluid), {peer['per_step']} steps per 1/60 s "
            "(vacuum drift "
            f"{peer['drift'] * 1e3:.1f} mm <= 2 % of {peer['swim'] * 1e3:.0f} mm): "
            f"{peer['mujoco']:.1f} "
            f"fish-s per s; ours {peer['ours']:.1f} fish-s per s = "
            f"{peer['ours'] / peer['mujoco']:.2f}x "
            "(goal >= 1.0x)"
        )
    for engine in ("pybullet", "mujoco"):
        grid = grid_projection(repeats, engine)
        print(
            "   paper's grid (6 densities x 30 trials + 3 and 5 joints x 30 trials, 250 x 30 x "
            f"300), {engine}: "
            f"s/gen {grid['gen_s'][2]:.3f} / {grid['gen_s'][3]:.3f} / {grid['gen_s'][5]:.3f} "
            "(2/3/5 joints) -> "
            f"{grid['grid_h_2cores']:.2f} h on 2 cores at perfect scaling (goal < 2 h)"
        )
    ceiling_rows(repeats)
    for engine in ("pybullet", "mujoco"):
        vec, inproc = vector_env_speed(engine, repeats)
        print(
            f"   the Gymnasium vector environment, 30 fish, {engine}: {vec:.0f} fish-steps/s "
            f"against the in-process evaluator's {inproc:.0f} = {vec / inproc:.2f}x (goal >= "
            "0.8x)",
            flush=True,
        )
    print("   (the MuJoCo world from here on: the engine of the replication)")
    cz = two_core_ceiling(2 if quick else 3, "mujoco")
    print(
        f"   two cores at all: one evaluator alone {cz['alone']:.3f} s/gen, each of two run at "
        "once "
        f"{cz['both']:.3f} s/gen: two busy processes give at most "
        f"{2 * cz['alone'] / cz['both']:.2f}x here. "
        f"A batch of 15 alone {cz['half']:.3f} s/gen: a generation split between two sims gains "
        "at most "
        f"{cz['alone'] / cz['half']:.2f}x even on two free cores"
    )
    sc = experiment_scaling(4, 3 if quick else 5, "mujoco")
    if sc:
        print(
            f"   experiment trials, 2 jobs vs 1 (4 trials, water): {sc[1]:.1f} s / {sc[2]:.1f} s "
            "= "
            f"{sc[1] / sc[2]:.2f}x (goal >= 1.8x; includes the gait sweep and process start-up)"
        )
    cluster_rows(2 if quick else 3)
    return ros_rows(quick)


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


if __name__ == "__main__":
    sys.exit(substeps_table() if "--substeps-table" in sys.argv else main("--quick" in sys.argv))
