"""Bodies of unequal boxes (bodies/*.urdf) in both engines, checked against numbers worked out by
hand from physics: the start pose (the whole fish's centre of mass at the origin), each box's
mass and buoyancy, Newton's law for the centre of mass of a fish that only changes its shape
(it stays put in a vacuum, weighted by the boxes' masses, not their count), and the terminal
velocity of a heavy tapered plate falling flat; and the two engines swimming the same gait to
the same distance."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fluid_sim_node import ConfigError, SimConfig, open_world

ROOT = Path(__file__).resolve().parents[1]
TAPERED = (ROOT / "bodies" / "tapered_fish.urdf").read_text()
LONG_TAIL = (ROOT / "bodies" / "long_tail_fish.urdf").read_text()
ENGINES = ["pybullet", "mujoco"]


def _gait(t: int, n: int, amplitude: float = 0.5) -> np.ndarray:
    """A travelling wave, head to tail, 2 Hz at the 60 Hz control step."""
    return amplitude * np.sin(2 * np.pi * 2.0 * t / 60.0 - 1.0 * np.arange(n))


@pytest.mark.parametrize("engine", ENGINES)
def test_the_tapered_fish_starts_with_its_centre_of_mass_at_the_origin(engine):
    """Three 10 cm boxes, 12, 9 and 6 cm wide, 1 cm thick, in water: masses rho V = 0.119784,
    0.089838 and 0.059892 kg (0.269514 kg in all); the centres 0, 10 and 20 cm behind the head's,
    so the head's sits at (0.09 x 0.1 + 0.06 x 0.2) / 0.27 = 0.0777... m and the fish's centre of
    mass at 0. Buoyancy rho V g on each box, 1.17472 ... N on the head."""
    config = SimConfig(engine=engine, batch_size=2).with_body(TAPERED)
    with open_world(config) as w:
        np.testing.assert_allclose(w.box_masses, [0.119784, 0.089838, 0.059892], rtol=1e-12)
        assert w.fish_mass == pytest.approx(0.269514, rel=1e-12)
        head = 0.021 / 0.27
        np.testing.assert_allclose(
            w.body_positions()[0, :, 0], [head, head - 0.1, head - 0.2], atol=1e-15
        )
        np.testing.assert_allclose(w.com_position(), 0.0, atol=1e-15)
        buoyancy = w.fluid_forces()[0][0, :, 2]
        np.testing.assert_allclose(
            buoyancy, 998.2 * 9.807 * np.array([1.2e-4, 0.9e-4, 0.6e-4]), rtol=1e-12
        )
        assert w.joint_names == ["head_to_trunk", "trunk_to_tail"]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("text", [TAPERED, LONG_TAIL], ids=["tapered", "long tail"])
def test_a_fish_of_unequal_boxes_that_only_changes_its_shape_stays_put(engine, text):
    """No gravity, no fluid: the only forces are the motors', internal, so the centre of mass
    (mass-weighted) stays where it starts, at 0, while the fish flaps for 2 s. The mean of the
    boxes' centres (what equal boxes would use) does move: a law that used it would drift."""
    config = SimConfig(engine=engine, gravity=0.0, batch_size=1).with_body(text)
    with open_world(config) as w:
        n = w.n
        mean_moved = 0.0
        for t in range(120):
            w.step(_gait(t, n)[None], fluid=False)
            np.testing.assert_allclose(w.com_position(), 0.0, atol=1e-12)
            np.testing.assert_allclose(w.com_velocity(), 0.0, atol=1e-10)
            mean_moved = max(mean_moved, np.abs(w.body_positions()[0].mean(axis=0)).max())
        assert mean_moved > 1e-3  # the unweighted mean swings by millimetres
        assert np.abs(w.joint_angles()).max() > 0.3  # the fish did flap


@pytest.mark.parametrize("engine", ENGINES)
def test_a_heavy_tapered_plate_falls_flat_at_its_terminal_velocity(engine):
    """A tapered fish of 1.5 times water's density, flat, falls broadside (-z). On each box
    weight minus buoyancy, (rho_b - rho_f) A T g, meets the pressure law's drag on its broad
    face, 1/2 C_D rho_f A v^2: v_t = sqrt(2 (rho_b - rho_f) g T / (C_D rho_f)) =
    sqrt(2 x 499.1 x 9.807 x 0.01 / (1.5 x 998.2)) = 0.25573 m/s whatever the box's width, so
    the chain stays flat (the motors hold it straight anyway)."""
    config = SimConfig(engine=engine, body_density=1.5 * 998.2, batch_size=1).with_body(TAPERED)
    vt = math.sqrt(2 * 0.5 * 998.2 * 9.807 * 0.01 / (1.5 * 998.2))
    with open_world(config) as w:
        for _ in range(240):  # 4 s: many times the time constant v_t / g'
            w.step(np.zeros((1, w.n)))
        v = w.body_velocities()[0]
        np.testing.assert_allclose(v[:, 2], -vt, rtol=2e-3)
        np.testing.assert_allclose(v[:, :2], 0.0, atol=1e-9)
        np.testing.assert_allclose(w.joint_angles(), 0.0, atol=1e-9)


def test_both_engines_swim_the_tapered_fish_alike():
    """The same gait, 3 s in water: PyBullet and MuJoCo agree on the distance to 2 % (as they do
    for the built-in fish, docs/model.md "Two engines"), and it is forward and not nothing."""
    out = {}
    for engine in ENGINES:
        config = SimConfig(engine=engine, batch_size=1).with_body(TAPERED)
        with open_world(config) as w:
            for t in range(180):
                w.step(_gait(t, w.n)[None])
            out[engine] = float(w.forward_displacement()[0])
    assert abs(out["pybullet"]) > 5e-3, out
    assert out["mujoco"] == pytest.approx(out["pybullet"], rel=0.02), out


def test_a_body_the_engines_cannot_build_is_refused_in_one_line():
    """A joint about another axis, or boxes not laid end to end, or a joint count the config
    contradicts: one line naming it."""
    tilted = TAPERED.replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 1"/>', 1)
    apart = TAPERED.replace('<origin xyz="-0.1 0 0"/>', '<origin xyz="-0.12 0 0"/>', 1)
    cases = [
        (dict(robot_description=tilted), "joint head_to_trunk: axis (0 0 1)"),
        (dict(robot_description=apart), "joint head_to_trunk: its origin (-0.12 0 0)"),
        (dict(robot_description=TAPERED, joints=3), "robot_description: its body has 2 joints"),
        (
            dict(robot_description=TAPERED, engine="mujoco", added_mass=1.0),
            "added_mass takes equal boxes",
        ),
    ]
    for kwargs, words in cases:
        with pytest.raises(ConfigError) as err:
            SimConfig(**kwargs)
        assert words in str(err.value) and "\n" not in str(err.value), str(err.value)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("drag_model", ["pressure", "paper"])
def test_a_fish_of_unequal_boxes_moves_in_a_batch_bit_for_bit_as_alone(engine, drag_model):
    """Determinism across batch sizes (what makes a run through ROS, 30 fish a world, score what
    the same genome scores alone in-process): the tapered fish's trajectory in a batch of 1 and
    of 7 (the others on other gaits) is the same to the last bit."""
    runs = []
    for N in (1, 7):
        config = SimConfig(engine=engine, drag_model=drag_model, batch_size=N)
        with open_world(config.with_body(TAPERED)) as w:
            rng = np.random.default_rng(3)
            for t in range(90):
                targets = rng.uniform(-0.6, 0.6, (N, w.n))
                targets[0] = _gait(t, w.n)
                w.step(targets)
            runs.append((w.body_positions()[0], w.body_velocities()[0], w.joint_angles()[0]))
    for alone, batched in zip(*runs):
        assert np.array_equal(alone, batched)


@pytest.mark.parametrize("text", [TAPERED, LONG_TAIL], ids=["tapered", "long tail"])
def test_mujocos_own_urdf_loader_reads_the_example_bodies_as_the_world_builds_them(text):
    """An independent reader of the same file: MuJoCo's URDF loader compiles each example body
    to boxes of the sizes the world simulates, at the places the world puts them (relative to
    the head's box, the fish straight), hinged about y where the world hinges them."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(text)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    with open_world(SimConfig(engine="mujoco", batch_size=1).with_body(text)) as w:
        np.testing.assert_allclose(2 * m.geom_size, w.box_sizes, rtol=1e-12)
        mine = w.body_positions()[0] - w.body_positions()[0, 0]
        theirs = d.geom_xpos - d.geom_xpos[0]
        np.testing.assert_allclose(theirs, mine, atol=1e-12)
        hinges = d.xanchor - d.geom_xpos[0]  # each joint's anchor: the rear end of its parent
        ends = mine[:-1] - np.c_[w.box_sizes[:-1, 0] / 2, np.zeros((w.n, 2))]
        np.testing.assert_allclose(hinges, ends, atol=1e-12)
        np.testing.assert_allclose(m.jnt_axis, np.tile([0.0, 1.0, 0.0], (w.n, 1)))
        assert [m.joint(i).name for i in range(m.njnt)] == w.joint_names
