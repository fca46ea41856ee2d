"""The MuJoCo world's compiled path (issue 26) against the Python path it replaces, bit for bit:
numpy's tanh called by address, the compiled network, the compiled control step (engine steps
and divergence), the compiled episode, and the batch split over threads. The Python path is
itself checked against hand-derived physics in test_engines.py and test_physics.py; equality to
the last bit here carries those checks over (and keeps PHYSICS_VERSION)."""

from __future__ import annotations

import numpy as np
import pytest

from controller_node import GenomeLayout, Network
from controller_node.kernels import NetworkKernel
from evolution_node.episode_kernel import run_compiled
from evolution_node.evaluator import Evaluator, run_episode
from fluid_sim_node import SimConfig, open_world
from fluid_sim_node.world import BatchWorld
from fluidfish import native


def _genomes(joints: int, count: int, seed: int = 1) -> np.ndarray:
    layout = GenomeLayout(joints)
    rng = np.random.default_rng(seed)
    g = rng.uniform(-1.5, 1.5, (count, layout.size))
    g[:, layout.alpha_index] = rng.uniform(0.1, 2.0, count)
    return g


def _same(a, b) -> bool:
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def test_numpys_tanh_loop_called_by_address_is_np_tanh_for_every_length_and_offset():
    """The loop numpy dispatched on this CPU, not the C library's tanh (which differs in the
    last bit for about a quarter of inputs: checked too, so that the test means something)."""
    from numba import njit

    from controller_node.kernels import _tanh_pairs

    fn, data = native.ufunc_loop(np.tanh, "d")
    rng = np.random.default_rng(0)
    x = rng.normal(0.0, 3.0, 200_001)
    want = np.tanh(x)
    meta = np.zeros(5, dtype=np.int64)
    for start, length in [(0, 2), (1, 6), (3, 34), (5, 130), (0, 200_000)]:
        u = x[start : start + length].reshape(-1, 2).copy()
        _tanh_pairs(fn, data, u, meta)
        assert np.array_equal(u.ravel(), want[start : start + length]), (start, length)

    @njit
    def libm_tanh(v):
        return np.tanh(v)

    assert (libm_tanh(x) != want).mean() > 0.05  # the C library's tanh is another function


@pytest.mark.parametrize("joints", [1, 2, 3, 5])
def test_the_compiled_network_is_the_numpy_network_bit_for_bit(joints):
    rng = np.random.default_rng(joints)
    for count in (1, 7, 30):
        net = Network(joints, _genomes(joints, count, joints))
        kernel = NetworkKernel(net)
        for _ in range(50):
            theta = rng.normal(0.0, 0.5, (count, joints))
            omega = rng.normal(0.0, 5.0, (count, joints))
            assert np.array_equal(kernel.targets(theta, omega), net.targets(theta, omega))


CASES = {
    "water, 2 joints": dict(joints=2),
    "air, neutral, 5 joints": dict(joints=5, fluid_density=1.2),
    "air, heavy body, 3 joints": dict(joints=3, fluid_density=1.2, body_density=998.2),
    "diverging": dict(joints=2, runaway_speed=0.02),
    "water, skin friction, 3 joints": dict(joints=3, skin_friction=0.05),
}


@pytest.mark.parametrize("case", CASES)
def test_the_compiled_control_step_is_the_python_engine_steps_bit_for_bit(case):
    """Every array of the world after random targets, the motors off and the fluid off for some
    steps, and (in the diverging case) fish flagged and held mid-episode."""
    sim = SimConfig(batch_size=6, engine="mujoco", **CASES[case])
    rng = np.random.default_rng(7)
    still = np.arange(6) < 3 if case == "diverging" else np.zeros(6, dtype=bool)
    plan = [
        (
            np.where(still[:, None], 0.0, rng.uniform(-0.7, 0.7, (6, sim.joints))),
            t % 17 == 5,
            t % 23 == 11 and case != "diverging",  # (falling without buoyancy: every fish runs)
        )
        for t in range(150)
    ]
    out = []
    for compiled in (True, False):
        with open_world(sim) as w:
            assert w.compiled
            if not compiled:
                w._control_step = lambda p, f, w=w: BatchWorld._control_step(w, p, f)
            xs = []
            for targets, passive, no_fluid in plan:
                w.step(targets, passive=passive, fluid=not no_fluid)
                xs.append(w.forward_displacement())
            out.append(
                [
                    np.array(xs),
                    w.body_positions(),
                    w.body_orientations(),
                    w.body_velocities(),
                    w.body_angular_velocities(),
                    w.joint_angles(),
                    w.joint_velocities(),
                    *w.fluid_forces(),
                    w.diverged.copy(),
                    w.data.qpos.copy(),
                    w.data.qvel.copy(),
                ]
            )
    for a, b in zip(*out):
        assert _same(a, b)
    if case == "diverging":
        assert 0 < out[0][-3].sum() < 6  # some fish held, some not


@pytest.mark.parametrize("case", CASES)
def test_a_compiled_episode_is_the_python_episode_bit_for_bit(case):
    sim = SimConfig(batch_size=8, engine="mujoco", **CASES[case])
    genomes = _genomes(sim.joints, 8)
    if case == "diverging":  # half the fish never move (a zero network), half run away
        genomes[:4, : GenomeLayout(sim.joints).alpha_index] = 0.0
    net = Network(sim.joints, genomes)
    with open_world(sim) as w:
        want = run_episode(w, net, 200)
        got = run_compiled(w, net, 200)
        assert w.steps_taken == 200
    assert _same(got[0], want.fitness) and _same(got[1], want.distance)
    assert _same(got[2], want.diverged)
    if case == "diverging":
        assert 0 < got[2].sum() < 8 and np.isnan(got[0][got[2]]).all()
    else:
        assert np.isfinite(got[0]).all()


@pytest.mark.parametrize("rho", [1.2, 998.2])
def test_a_world_with_skin_friction_steps_as_the_numpy_law_to_rounding(rho):
    """The compiled world with skin friction against the same world stepping the numpy law
    (`DragIntegrator.forces`, what tests/test_fluid_physics.py checks by hand) engine step by
    engine step: the same fish to rounding after 120 control steps of random targets, and
    visibly apart from the fish without skin friction (the coefficient reaches the kernel)."""
    rng = np.random.default_rng(11)
    plan = rng.uniform(-0.7, 0.7, (120, 4, 3))
    ends = {}
    for label, cf, compiled in (("kernel", 0.05, True), ("numpy", 0.05, False), ("none", 0, True)):
        sim = SimConfig(
            batch_size=4, engine="mujoco", joints=3, fluid_density=rho, skin_friction=cf
        )
        with open_world(sim) as w:
            assert w.compiled
            if not compiled:
                w._compiled_drag = False  # the numpy law, engine step by engine step
                w.reset()
            for targets in plan:
                w.step(targets)
            ends[label] = (w.body_positions(), w.joint_angles(), w.body_velocities())
    for k, n in zip(ends["kernel"], ends["numpy"]):
        np.testing.assert_allclose(k, n, rtol=1e-7, atol=1e-9)
    apart = np.abs(ends["kernel"][0] - ends["none"][0]).max()
    assert apart > 1e-4


def test_the_batch_split_over_threads_gives_the_fitness_of_one_world():
    sim = SimConfig(batch_size=7, engine="mujoco", joints=3)
    genomes = _genomes(3, 7, seed=3)
    outcomes = []
    for threads in (1, 2, 3):
        with Evaluator(sim, steps=120, threads=threads) as ev:
            assert ev.threads == threads
            outcomes.append(ev.evaluate(genomes))
            outcomes.append(ev.evaluate(genomes))  # the worlds are reused
    with open_world(sim) as w:
        python = run_episode(w, Network(3, genomes), 120)
    for o in outcomes:
        assert _same(o.fitness, python.fitness) and _same(o.distance, python.distance)


def test_threads_are_refused_where_the_world_is_not_compiled_in_one_line():
    for sim in (
        SimConfig(batch_size=4),
        SimConfig(batch_size=4, engine="mujoco", drag_model="paper"),
    ):
        with pytest.raises(ValueError, match="^threads > 1 needs the compiled MuJoCo world") as e:
            Evaluator(sim, steps=10, threads=2)
        assert "\n" not in str(e.value)
    assert SimConfig(engine="mujoco", skin_friction=0.01).compiled
    assert SimConfig(engine="mujoco").compiled and not SimConfig().compiled


def test_a_kernels_cache_goes_when_a_file_it_calls_into_changes(tmp_path):
    """numba checks a cached kernel against its own file only; fresh_cache drops the cache of a
    module whose dependencies changed, and keeps it otherwise."""
    module, dep = tmp_path / "mod.py", tmp_path / "dep.py"
    module.write_text("x = 1\n")
    dep.write_text("y = 1\n")
    cache = tmp_path / "__pycache__"
    native.fresh_cache(str(module), str(dep))
    cached = [cache / "mod.f-3.py311.nbi", cache / "mod.f-3.py311.1.nbc"]
    other = cache / "other.g-1.py311.nbi"
    for f in (*cached, other):
        f.write_bytes(b"compiled")
    native.fresh_cache(str(module), str(dep))
    assert all(f.exists() for f in cached)  # nothing changed: kept
    dep.write_text("y = 2\n")
    native.fresh_cache(str(module), str(dep))
    assert not any(f.exists() for f in cached) and other.exists()


def test_a_fish_blowing_up_inside_the_compiled_step_is_held_and_the_others_go_on():
    """A huge joint speed (MuJoCo warns of a bad acceleration and velocity, a warning its Python
    callback takes from inside compiled code, here also without the GIL on a thread): that fish
    is flagged and held, the others move as in a world without it."""
    import threading

    import mujoco

    sim = SimConfig(engine="mujoco", batch_size=3)
    targets = np.full((3, 2), 0.3)
    with open_world(sim) as w, open_world(sim) as calm:
        w.step(targets)
        calm.step(targets)
        w.data.qvel[8 + 6] = 1e30  # fish 1's first joint
        for _ in range(3):
            w.step(targets)
            calm.step(targets)

        def more():
            for _ in range(10):
                w.step(targets)
                calm.step(targets)

        t = threading.Thread(target=more)
        t.start()
        t.join()
        warned = w.data.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)].number
        assert warned > 0 and w.diverged.tolist() == [False, True, False]
        assert not calm.diverged.any()
        for k in (0, 2):
            assert np.array_equal(w.body_positions()[k], calm.body_positions()[k])
        assert np.array_equal(w.body_positions()[1], w._rest[0])  # held at the start


def test_a_closed_world_refuses_to_step_rather_than_touch_freed_memory():
    w = open_world(SimConfig(engine="mujoco", batch_size=2))
    w.step(np.zeros((2, 2)))
    w.close()
    with pytest.raises(RuntimeError, match="^the world is closed$"):
        w.step(np.zeros((2, 2)))
    with pytest.raises(RuntimeError, match="^the world is closed$"):
        w.kernel_arrays()
