"""`fluidfish episode` as a user runs it: the CSV, the JSON line, the one-line errors."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller_node import GenomeLayout, save_genome_file
from evolution_node import Evaluator
from fluid_sim_node import SimConfig

BIN = Path(sys.prefix) / "bin"
FLUIDFISH = str(BIN / "fluidfish")


def run(*args):
    return subprocess.run([FLUIDFISH, *args], capture_output=True, text=True, timeout=120)


def test_episode_writes_the_trajectory_and_prints_fitness(tmp_path):
    out = tmp_path / "ep.csv"
    p = run(
        "episode",
        "--genome",
        "random:3",
        "--joints",
        "3",
        "--steps",
        "90",
        "--fluid-density",
        "400",
        "--out",
        str(out),
    )
    assert p.returncode == 0, p.stderr
    result = json.loads(p.stdout)
    rows = list(csv.DictReader(open(out)))
    assert list(rows[0]) == [
        "t",
        "x",
        "y",
        "z",
        "vx",
        "vy",
        "vz",
        "theta_0",
        "omega_0",
        "theta_1",
        "omega_1",
        "theta_2",
        "omega_2",
    ]
    assert len(rows) == 91 and float(rows[-1]["t"]) == pytest.approx(1.5)
    x = np.array([float(r["x"]) for r in rows])
    # Eq. 11 by hand from the CSV: the sum over t of the displacement from the start.
    assert result["fitness"] == pytest.approx(np.sum(x - x[0]), rel=1e-9, abs=1e-15)
    assert result["distance"] == pytest.approx(x[-1] - x[0], rel=1e-9, abs=1e-15)
    # The same as the evaluator's, for the same genome.
    g = GenomeLayout(3).random(np.random.default_rng(3))
    with Evaluator(SimConfig(joints=3, fluid_density=400.0), steps=90) as ev:
        assert ev.evaluate(g[None]).fitness[0] == result["fitness"]


def test_episode_reads_a_genome_file_and_zeros_hold_straight(tmp_path):
    g = GenomeLayout(2).random(np.random.default_rng(8))
    f = tmp_path / "g.json"
    save_genome_file(f, 2, g)
    p = run("episode", "--genome", str(f), "--steps", "30")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["joints"] == 2 and json.loads(p.stdout)["genome"] == str(f)
    out = tmp_path / "z.csv"
    p = run("episode", "--genome", "zeros", "--steps", "30", "--out", str(out))
    rows = list(csv.DictReader(open(out)))
    assert json.loads(p.stdout)["fitness"] == 0.0 and all(float(r["theta_0"]) == 0.0 for r in rows)


def test_episode_of_a_runs_genome_runs_in_that_runs_physics_unless_told(tmp_path):
    """A best_genome.json beside its run's config.json (an air run, 3 joints' worth of torque
    changed too) re-runs in that run's fluid, said in one line; a flag overrides it, said too;
    the fitness is the evaluator's in the physics each names."""
    g = GenomeLayout(2).random(np.random.default_rng(5))
    save_genome_file(tmp_path / "best_genome.json", 2, g)
    (tmp_path / "config.json").write_text(
        json.dumps({"fluid_density": 1.2, "max_torque": 0.02, "joints": 2, "seed": 4})
    )
    p = run("episode", "--genome", str(tmp_path / "best_genome.json"), "--steps", "40")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert (out["fluid_density"], out["max_torque"]) == (1.2, 0.02)
    assert p.stderr.strip().splitlines() == [
        f"fluidfish episode: the genome's run ({tmp_path / 'config.json'}) had fluid_density "
        "1.2, max_torque 0.02: the episode runs in it (a flag overrides)"
    ]
    with Evaluator(SimConfig(fluid_density=1.2, max_torque=0.02), steps=40) as ev:
        assert ev.evaluate(g[None]).fitness[0] == out["fitness"]
    p = run(
        "episode", "--genome", str(tmp_path / "best_genome.json"), "--steps", "40",
        "--fluid-density", "998.2",
    )  # fmt: skip
    out = json.loads(p.stdout)
    assert (out["fluid_density"], out["max_torque"]) == (998.2, 0.02)
    assert "not the physics the genome evolved in" in p.stderr
    assert "fluid_density 1.2 there, 998.2 here" in p.stderr


@pytest.mark.parametrize(
    "args, words",
    [
        (["--fluid-density", "-1"], "--fluid-density"),
        (["--body-density", "abc"], "not a number"),
        (["--joints", "0"], "--joints"),
        (["--steps", "0"], "--steps"),
        (["--drag-model", "magic"], "--drag-model"),
        (["--genome", "/nonexistent.json"], "does not exist"),
        (["--genome", "random:x"], "integer seed"),
        (["--out", "/nonexistent/dir/x.csv"], "does not exist"),
    ],
)
def test_bad_flags_exit_with_one_line(args, words):
    p = run("episode", *args)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in p.stderr


def test_genome_for_another_body_is_refused(tmp_path):
    f = tmp_path / "g.json"
    save_genome_file(f, 2, GenomeLayout(2).zeros())
    p = run("episode", "--genome", str(f), "--joints", "3")
    assert p.returncode == 2 and "2-joint" in p.stderr


@pytest.mark.ros
def test_evolve_precedence_flag_over_params_file_over_defaults(tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text(
        "/**:\n  ros__parameters:\n    generations: 2\n    population: 4\n    fluid_density: 1.2\n"
        "    steps: 30\n"
    )
    out = tmp_path / "run"
    p = subprocess.run(
        [
            FLUIDFISH,
            "evolve",
            "--params-file",
            str(params),
            "--generations",
            "3",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert p.returncode == 0, p.stderr
    config = json.loads((out / "config.json").read_text())
    assert config["generations"] == 3  # the flag beats the file
    assert (
        config["population"] == 4 and config["fluid_density"] == 1.2 and config["steps"] == 30
    )  # the file
    assert config["joints"] == 2 and config["seed"] == 1  # neither: the node's defaults
    assert len((out / "generations.csv").read_text().splitlines()) == 1 + 3
    assert "3 generations x 4" in p.stdout and "rho = 1.2" in p.stdout


@pytest.mark.parametrize(
    "command, flag, cls, name",
    [
        ("episode", "--substeps", "SimConfig", "substeps"),
        ("episode", "--max-torque", "SimConfig", "max_torque"),
        ("episode", "--fluid-density", "SimConfig", "fluid_density"),
        ("episode", "--body-density", "SimConfig", "body_density"),
        ("episode", "--joints", "SimConfig", "joints"),
        ("episode", "--steps", "EvolutionConfig", "steps"),
        ("evolve", "--generations", "EvolutionConfig", "generations"),
        ("evolve", "--record-every", "EvolutionConfig", "record_every"),
        ("experiment", "--generations", "EvolutionConfig", "generations"),
        ("experiment", "--population", "EvolutionConfig", "population"),
        ("experiment", "--seed", "EvolutionConfig", "seed"),
    ],
)
def test_flags_take_their_range_and_help_from_the_parameter_declaration(command, flag, cls, name):
    """One declaration per parameter: the flag refuses what the node would, naming the same range,
    and its help is the parameter's description."""
    from evolution_node.config import EvolutionConfig
    from fluid_sim_node import SimConfig, SimNodeConfig
    from fluidfish.params import param_specs
    from fluidfish_lab.cli import build_parser

    classes = {
        "SimConfig": SimConfig,
        "SimNodeConfig": SimNodeConfig,
        "EvolutionConfig": EvolutionConfig,
    }
    (spec,) = [s for s in param_specs(classes[cls]) if s.name == name]
    too_big = spec.range[1] * 10 + 1
    p = run(command, *(["all"] if command == "experiment" else []), flag, str(int(too_big)))
    assert (
        p.returncode == 2 and f"must be in [{spec.range[0]:g}, {spec.range[1]:g}]" in p.stderr
    ), p.stderr
    sub = build_parser()._subparsers._group_actions[0].choices[command]
    (action,) = [a for a in sub._actions if flag in a.option_strings]
    assert action.help.startswith(spec.description.split(" (")[0][:20])


def test_a_simulator_setting_a_run_owns_is_declared_once_and_reaches_the_whole_run():
    """Every simulator field declared run=True (fluid_sim_node.config) is, from that declaration
    alone: an evolution node parameter with the same default, range and choices, a flag of
    `fluidfish evolve`, a parameter the run sets on every simulator, and a field of the run's
    config.json (the resume check)."""
    from dataclasses import asdict

    from evolution_node.config import RUN_SETTINGS, EvolutionConfig
    from fluid_sim_node.config import RUN_FIELDS, RUN_NODE_FIELDS, SimNodeConfig
    from fluidfish.params import param_specs
    from fluidfish_lab.cli import build_parser

    assert {"fluid_density", "joints", "engine", "max_torque"} <= set(RUN_FIELDS)
    assert set(RUN_NODE_FIELDS) == set(RUN_FIELDS) | {"steps"}
    sim = {s.name: s for s in param_specs(SimNodeConfig)}
    run = {s.name: s for s in param_specs(EvolutionConfig)}
    evolve = next(
        a for a in build_parser()._subparsers._group_actions[0].choices.items() if a[0] == "evolve"
    )[1]
    flags = {o for a in evolve._actions for o in a.option_strings}
    config = EvolutionConfig()
    for name in RUN_NODE_FIELDS:
        assert (run[name].default, run[name].range, run[name].choices) == (
            sim[name].default,
            sim[name].range,
            sim[name].choices,
        ), name
        flag = {"robot_description": "--body"}.get(name, "--" + name.replace("_", "-"))
        assert flag in flags, name  # robot_description's is --body FILE (the URDF's text)
        assert name in asdict(config)
    assert set(config.worker_parameters(7)) == set(RUN_NODE_FIELDS) | {"batch_size"}
    assert set(RUN_SETTINGS) >= set(RUN_NODE_FIELDS) | {
        "population",
        "generations",
        "algorithm",
        "seed",
    }


@pytest.mark.parametrize(
    "command",
    ["episode", "evolve", "worker", "experiment", "analyze", "replay", "report", "bench", "soak"],
)
def test_every_subcommands_help_prints(command, capsys):
    """--help formats every flag's help (a declaration's text with a '%' once broke argparse)."""
    from fluidfish_lab.cli import build_parser

    with pytest.raises(SystemExit) as done:
        build_parser().parse_args([command, "--help"])
    assert done.value.code == 0
    assert "usage: fluidfish " + command in capsys.readouterr().out


@pytest.mark.parametrize("value", ["300", "-1", "w1"])
def test_a_ros_domain_id_that_is_not_one_is_refused_before_anything_starts(value, tmp_path):
    """ROS_DOMAIN_ID outside 0-232 (DDS's port mapping), for the CLI and a node alike: one line,
    exit 2, no results folder made."""
    env = dict(os.environ, ROS_DOMAIN_ID=value)
    out = tmp_path / "run"
    for cmd in (
        [str(BIN / "fluidfish"), "evolve", "--generations", "1", "--out", str(out)],
        [str(BIN / "fluidfish"), "replay", str(tmp_path / "any-bag")],
        [str(BIN / "fluidfish"), "topic", "list"],
        [str(BIN / "fluid_sim_node")],
    ):
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=60)
        assert p.returncode == 2, p.stderr
        (line,) = p.stderr.strip().splitlines()
        assert line.endswith(
            f"ROS_DOMAIN_ID={value} is not a ROS domain: DDS maps domain d to UDP ports "
            "7400 + 250 d, so it must be an integer 0-232 (0-101 keeps clear of Linux's "
            "ephemeral ports)"
        )
    assert not out.exists()


def test_episode_draws_the_fish_as_a_gif_with_its_head_leading(tmp_path):
    """`episode --gif`: a frame every third step (301 states -> 101 frames), the fish moving
    between them, and the head (orange) drawn ahead of the rest of the body (blue) in +x, where
    a swimming fish's head is."""
    from PIL import Image

    gif = tmp_path / "fish.gif"
    p = run("episode", "--gait", "sine:2:45", "--engine", "mujoco", "--gif", str(gif))
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["gif"] == str(gif)
    im = Image.open(gif)
    assert im.n_frames == 101
    frames = []
    for k in (0, im.n_frames - 1):
        im.seek(k)
        frames.append(np.asarray(im.convert("RGB")).astype(int))
    assert not np.array_equal(frames[0], frames[1])

    def orange(rgb):
        return (abs(rgb[..., 0] - 255) < 40) & (abs(rgb[..., 1] - 127) < 40) & (rgb[..., 2] < 60)

    def blue(rgb):
        return (rgb[..., 0] < 60) & (abs(rgb[..., 1] - 119) < 40) & (rgb[..., 2] > 150)

    # The legend's swatch is the same in every frame, the fish has swum away from where it was:
    # the pixels of the last frame that were not of that colour in the first are the fish's.
    head_x = np.nonzero(orange(frames[1]) & ~orange(frames[0]))[1]
    body_x = np.nonzero(blue(frames[1]) & ~blue(frames[0]))[1]
    assert head_x.size > 20 and body_x.size > 20
    assert head_x.mean() > body_x.mean()
    bad = run("episode", "--gif", str(tmp_path / "no" / "fish.gif"))
    assert bad.returncode == 2 and "folder" in bad.stderr and "does not exist" in bad.stderr


@pytest.mark.parametrize("exe", ["fluid_sim_node", "controller_node", "evolution_node"])
def test_a_foreign_rclpy_on_pythonpath_is_said_in_one_line(exe, tmp_path):
    """A sourced ROS distribution puts its rclpy, built for its own Python, on PYTHONPATH
    ahead of the venv's: here a stand-in that fails to load as such a build does. Each node says
    where that rclpy comes from in one line and exits 1 (no traceback)."""
    standin = tmp_path / "ros" / "lib" / "python3.12" / "site-packages" / "rclpy"
    standin.mkdir(parents=True)
    (standin / "__init__.py").write_text("from rclpy._rclpy_pybind11 import *  # noqa\n")
    env = dict(os.environ, PYTHONPATH=str(standin.parent))
    p = subprocess.run([str(BIN / exe)], capture_output=True, text=True, timeout=60, env=env)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 1 and len(lines) == 1, p.stderr
    assert lines[0].startswith(f"{exe}: rclpy comes from {standin}") and "PYTHONPATH" in lines[0]


def test_version_names_the_installed_distribution():
    from importlib.metadata import version

    p = subprocess.run([str(BIN / "fluidfish"), "--version"], capture_output=True, text=True)
    assert p.returncode == 0 and p.stdout == f"fluidfish {version('fluidfish')}\n"


def test_a_boolean_run_setting_is_a_true_or_false_flag():
    """com_correction (a run setting since the paper's literal setting is a control): its flag
    takes true/false as ROS reads a boolean, and refuses anything else in one line."""
    from fluidfish_lab.cli import build_parser

    args = build_parser().parse_args(["evolve", "--com-correction", "false"])
    assert args.com_correction is False
    assert build_parser().parse_args(["evolve", "--com-correction", "True"]).com_correction
    p = subprocess.run(
        [str(BIN / "fluidfish"), "evolve", "--com-correction", "maybe"],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and "'maybe' is not true or false" in p.stderr
