"""`make bench`, sections 1 and 2: the physics and the in-process evaluator, against bare
engines and MuJoCo's own; the two-core ceiling; the substeps table."""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fluidfish_lab.analysis.gaits import SWEEP, best_sine_gaits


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
            f"from fluidfish_lab.bench.measure import gen_seconds; "
            f"print(gen_seconds(2, {batch}, {repeats}, {engine!r}))"
        )
        procs = [
            subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
            for _ in range(copies)
        ]
        return max(float(p.communicate(timeout=900)[0].strip().splitlines()[-1]) for p in procs)

    return {"alone": run(30, 1), "both": run(30, 2), "half": run(15, 1)}


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t
