"""The two engines (`engine` = pybullet, mujoco) swim the same fish the same distances.

Both worlds share the fluid law, the servo law and the centre-of-mass law (fluid_sim_node.world)
but nothing of the mechanics: PyBullet's Featherstone with a velocity-motor constraint solved
by projected Gauss-Seidel, MuJoCo's own dynamics with the motor's box-bounded problem solved
exactly (fluid_sim_node.mujoco_world). Open-loop gaits are not chaotic, so their distances must
agree
closely; closed-loop networks can be (a 1e-9 change of the body's density moves some random
networks' fish by centimetres in PyBullet alone), so for them only the bulk is compared.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller_node import parse_gait
from controller_node.genome import GenomeLayout
from evolution_node.evaluator import Evaluator, run_episode
from fluid_sim_node import ConfigError, SimConfig, open_world

ROOT = Path(__file__).resolve().parents[1]

GAITS = ["sine:1:90", "sine:2:45", "sine:6:90", "stroke:1:3", "stroke:2:0.333"]


def distance(spec: str, solver_iterations: int | None = None, **kw) -> float:
    cfg = SimConfig(**kw)
    with open_world(cfg) as w:
        if solver_iterations:
            from fluid_sim_node.pybullet_world import pb

            pb.setPhysicsEngineParameter(
                numSolverIterations=solver_iterations, physicsClientId=w._client
            )
        return float(run_episode(w, parse_gait(spec, cfg.joints, cfg.time_step), 300).distance[0])


@pytest.mark.parametrize("joints", [2, 3, 5])
@pytest.mark.parametrize("rho", [1.2, 600.0, 998.2])
def test_the_engines_swim_open_loop_gaits_the_same_distances(rho, joints):
    """Default limits (the torque limit binds in water). Measured: 2 and 3 joints within 0.03 mm
    of each other, 5 joints within 2.6 mm (0.4 %): PyBullet's solver, not the physics (below)."""
    for spec in GAITS:
        pb_d = distance(spec, fluid_density=rho, joints=joints)
        mj_d = distance(spec, fluid_density=rho, joints=joints, engine="mujoco")
        rel, absolute = (1e-4, 1e-4) if joints < 5 else (6e-3, 1e-3)
        assert abs(pb_d - mj_d) <= rel * abs(pb_d) + absolute, (spec, pb_d, mj_d)


def test_the_five_joint_gap_is_pybullets_solver_iterations():
    """The 5-joint fish's motors are five coupled constraints; PyBullet's Gauss-Seidel (50
    iterations by default) leaves them 2.6 mm short in 0.64 m. Given 1000 iterations it lands
    within 0.01 mm of MuJoCo's exact solve: the MuJoCo world is the converged one."""
    kw = dict(fluid_density=1.2, joints=5)
    mj_d = distance("sine:2:45", engine="mujoco", **kw)
    default = distance("sine:2:45", **kw)
    converged = distance("sine:2:45", solver_iterations=1000, **kw)
    assert abs(default - mj_d) > 1e-3
    assert abs(converged - mj_d) < 1e-5


@pytest.mark.parametrize("rho", [1.2, 998.2])
def test_the_engines_agree_on_evolving_networks_in_bulk(rho):
    """30 random networks (what generation 0 evaluates): most fish move the same to a fraction of
    a millimetre; a few closed loops are chaotic and part ways (so do PyBullet's own with a
    1e-9 change of density), which moves the population's statistics little."""
    genomes = GenomeLayout(2).random(np.random.default_rng(11), 30)
    out = {}
    for engine in ("pybullet", "mujoco"):
        with Evaluator(
            SimConfig(engine=engine, batch_size=30, fluid_density=rho), steps=300
        ) as ev:
            out[engine] = ev.evaluate(genomes).distance
    diff = np.abs(out["pybullet"] - out["mujoco"])
    assert np.median(diff) < 1e-4
    assert np.mean(diff < 1e-3) >= 0.8
    assert abs(np.median(out["pybullet"]) - np.median(out["mujoco"])) < 2e-3


def test_an_unknown_engine_is_refused_with_one_line():
    with pytest.raises(ConfigError, match="engine must be one of pybullet, mujoco, got 'ode'"):
        SimConfig(engine="ode")


@pytest.mark.parametrize("cf", [0.0, 0.013, 0.5])
def test_the_compiled_drag_is_the_numpy_law(cf):
    """The MuJoCo world's compiled drag (fluid_sim_node.kernels) against DragIntegrator.forces,
    the law as the hand checks of tests/test_fluid_physics.py see it: random poses, velocities
    and accelerations of 200 boxes, air and water, without and with skin friction (0.5: a
    friction as large as the pressure drag, so that a wrong tangential term cannot hide),
    equal to rounding."""
    from scipy.spatial.transform import Rotation

    from fluid_sim_node import kernels
    from fluid_sim_node.fluid import ChainDrag, DragIntegrator

    rng = np.random.default_rng(4)
    B = 200
    R = Rotation.random(B, random_state=5).as_matrix()
    v, w, a = rng.normal(0, 2, (B, 3)), rng.normal(0, 20, (B, 3)), rng.normal(0, 10, (B, 3))
    for rho in (1.2, 998.2):
        d = DragIntegrator(
            (0.1, 0.1, 0.01), 0.1 * rho / 998.2, [8.4e-5, 8.4e-5, 1.7e-4], rho, 1.5, 1 / 240,
            cf=cf,
        )  # fmt: skip
        F_ref, T_ref = d.forces(R, v, w, a)
        F, T = np.empty((B, 3)), np.empty((B, 3))
        one = np.zeros(1, dtype=np.int64)
        stacked = (d._g, d._a_pair, d._G, d._n_all, d._a_all, d._Ht, np.diag(d._M).copy())
        kernels.pressure_drag(
            R, v, w, a, one, *(np.ascontiguousarray(x[None]) for x in stacked),
            0.5 * d.cd * d.rho, 0.5 * d.cf * d.rho, d.dt, F, T,
        )  # fmt: skip
        np.testing.assert_allclose(F, F_ref, rtol=1e-10, atol=1e-12 * np.abs(F_ref).max())
        np.testing.assert_allclose(T, T_ref, rtol=1e-10, atol=1e-12 * np.abs(T_ref).max())
        # A chain of four boxes, three of them different (a tapered fish with an equal pair):
        # each of the 200 rows is box row % 4, and each gets its own box's law.
        sizes = np.array(
            [(0.1, 0.12, 0.01), (0.1, 0.09, 0.01), (0.1, 0.09, 0.01), (0.2, 0.06, 0.02)]
        )
        masses = rho * sizes.prod(axis=1)
        inertias = masses[:, None] / 12 * ((sizes**2).sum(1)[:, None] - sizes**2)
        chain = ChainDrag(sizes, masses, inertias, rho, 1.5, 1 / 240, cf=cf)
        assert chain.shape_of.tolist() == [0, 1, 1, 2]
        F_ref, T_ref = chain.forces(R, v, w, a)
        for b in (0, 1, 2, 3, 7, 199):  # by hand: the row's own box alone
            own = DragIntegrator(
                sizes[b % 4], masses[b % 4], inertias[b % 4], rho, 1.5, 1 / 240, cf=cf
            )
            f, t = own.forces(R[b : b + 1], v[b : b + 1], w[b : b + 1], a[b : b + 1])
            np.testing.assert_allclose(F_ref[b], f[0], rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(T_ref[b], t[0], rtol=1e-12, atol=1e-15)
        kernels.pressure_drag(
            R, v, w, a, chain.shape_of, *chain.stacked(),
            0.5 * d.cd * d.rho, 0.5 * d.cf * d.rho, d.dt, F, T,
        )  # fmt: skip
        np.testing.assert_allclose(F, F_ref, rtol=1e-10, atol=1e-12 * np.abs(F_ref).max())
        np.testing.assert_allclose(T, T_ref, rtol=1e-10, atol=1e-12 * np.abs(T_ref).max())


@pytest.mark.parametrize("joints", [1, 2, 5, "tapered", "long tail"])
def test_the_compiled_centres_of_mass_are_mujocos_kinematics(joints):
    """kernels.fish_centres (each fish's centre of mass and its velocity from qpos/qvel by the
    chain's kinematics, what the MuJoCo world's centre-of-mass law uses instead of a second
    mj_step1) against MuJoCo's own forward kinematics: the subtree centre of mass and its linear
    velocity of each fish's base, for random poses, joint angles and velocities, for the
    built-in fish and for the example bodies of unequal boxes (masses weigh in); and
    kernels.centres_of_mass against the mean over a fish's boxes, bit for bit (equal boxes), or
    the mass-weighted mean (unequal)."""
    import mujoco

    from fluid_sim_node import SimConfig, kernels, open_world

    body = {"tapered": "tapered_fish", "long tail": "long_tail_fish"}.get(joints)
    if body:
        text = (ROOT / "bodies" / f"{body}.urdf").read_text()
        config = SimConfig(engine="mujoco", batch_size=4).with_body(text)
    else:
        config = SimConfig(engine="mujoco", batch_size=4, joints=joints)
    rng = np.random.default_rng(7)
    with open_world(config) as w:
        m, d = w.model, w.data
        N, n = 4, config.joints
        assert w.uniform == (body is None)
        for k in range(N):
            o, u = k * (7 + n), k * (6 + n)
            d.qpos[o : o + 3] = rng.normal(0, 0.5, 3)
            q = rng.normal(size=4)
            d.qpos[o + 3 : o + 7] = q / np.linalg.norm(q)
            d.qpos[o + 7 : o + 7 + n] = rng.uniform(-1.2, 1.2, n)
            d.qvel[u : u + 6 + n] = rng.normal(0, 2, 6 + n)
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)
        com, vcom = np.empty((N, 3)), np.empty((N, 3))
        lengths, masses = w.box_sizes[:, 0].copy(), w.box_masses.copy()
        kernels.fish_centres(d.qpos, d.qvel, n, lengths, masses, w.fish_mass, w.uniform, com, vcom)
        roots = np.arange(N) * (n + 1) + 1  # body 0 is the world; each fish's base follows
        np.testing.assert_allclose(com, d.subtree_com[roots], rtol=0, atol=1e-12)
        np.testing.assert_allclose(vcom, d.subtree_linvel[roots], rtol=0, atol=1e-11)

        pos, v = rng.normal(size=(N * (n + 1), 3)), rng.normal(size=(N * (n + 1), 3))
        kernels.centres_of_mass(pos, v, n + 1, masses, w.fish_mass, w.uniform, com, vcom)
        if w.uniform:
            assert np.array_equal(com, pos.reshape(N, n + 1, 3).sum(axis=1) / (n + 1))
            assert np.array_equal(vcom, v.reshape(N, n + 1, 3).sum(axis=1) / (n + 1))
        else:
            weights = masses / masses.sum()
            np.testing.assert_allclose(com, np.einsum("b,nbi->ni", weights, pos.reshape(N, -1, 3)))
            np.testing.assert_allclose(vcom, np.einsum("b,nbi->ni", weights, v.reshape(N, -1, 3)))


def test_the_compiled_centre_of_mass_law_is_newtons_second_law():
    """kernels.com_law against Newton's law written out here: each fish's centre of mass, now at
    (c, v_c), is put where (c0, v_c0) goes in one semi-implicit Euler step under gravity and the
    external forces, v' = v_c0 + dt (sum F / M - g z), c' = c0 + dt v', by shifting its base's
    position and linear velocity (the first 3 of its 7 qpos and 6 + n qvel) by the difference;
    the rest of qpos and qvel (orientation, spin, joints) is untouched."""
    from fluid_sim_node import kernels

    rng = np.random.default_rng(9)
    N, n = 5, 3
    B, M, g, dt = n + 1, 0.4, 9.807, 1 / 240
    com0, vcom0, com, vcom = (rng.normal(size=(N, 3)) for _ in range(4))
    xfrc = rng.normal(size=(N * B, 6))
    qpos, qvel = rng.normal(size=N * (7 + n)), rng.normal(size=N * (6 + n))
    q0, v0 = qpos.copy(), qvel.copy()
    kernels.com_law(com0, vcom0, com, vcom, xfrc, g, dt, M, B, qpos, qvel, n)
    force = xfrc[:, :3].reshape(N, B, 3).sum(axis=1)
    v_new = vcom0 + dt * (force / M - np.array([0.0, 0.0, g]))
    c_new = com0 + dt * v_new
    for k in range(N):
        o, u = k * (7 + n), k * (6 + n)
        np.testing.assert_allclose(
            qpos[o : o + 3], q0[o : o + 3] + c_new[k] - com[k], rtol=1e-14, atol=1e-15
        )
        np.testing.assert_allclose(
            qvel[u : u + 3], v0[u : u + 3] + v_new[k] - vcom[k], rtol=1e-14, atol=1e-15
        )
        assert np.array_equal(qpos[o + 3 : o + 7 + n], q0[o + 3 : o + 7 + n])
        assert np.array_equal(qvel[u + 3 : u + 6 + n], v0[u + 3 : u + 6 + n])
