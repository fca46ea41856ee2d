"""`fluidfish episode`: one in-process episode, driven by a network genome or an open-loop gait."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

from fluid_sim_node.body import shown
from fluid_sim_node.config import RUN_FIELDS

from .common import UserError, field_flag, with_body_joints

__all__ = ["register", "resolve_genome", "cmd_episode"]


def resolve_genome(spec: str, joints: int | None) -> tuple[int, np.ndarray, str]:
    """Turn --genome zeros | random[:SEED] | FILE.json into (joints, genome, description)."""
    from controller_node import GenomeError, GenomeLayout, load_genome_file

    if spec == "zeros":
        n = joints or 2
        return n, GenomeLayout(n).zeros(), "zeros"
    if spec == "random" or spec.startswith("random:"):
        seed_text = spec.partition(":")[2] or "0"
        try:
            seed = int(seed_text)
        except ValueError:
            raise UserError(
                f"--genome random:SEED needs an integer seed, got {seed_text!r}"
            ) from None
        n = joints or 2
        return n, GenomeLayout(n).random(np.random.default_rng(seed)), f"random:{seed}"
    try:
        file_joints, genome = load_genome_file(spec)
    except GenomeError as exc:
        raise UserError(str(exc)) from None
    if joints is not None and joints != file_joints:
        raise UserError(
            f"--joints {joints} but genome file {spec} is for a {file_joints}-joint fish"
        )
    return file_joints, genome, spec


def episode_physics(args, sim_cls) -> dict:
    """The episode's physics: each flag given; else, for a genome file in a results folder, the
    run's own (its config.json: a fish evolved in air re-runs in air, said in one line); else the
    simulator's default. A flag that differs from the run's is said too."""
    from fluidfish.params import param_specs

    defaults = {s.name: s.default for s in param_specs(sim_cls)}
    names = [n for n in RUN_FIELDS if n != "joints"]
    run, where = {}, None
    if args.genome and args.genome.endswith(".json") and args.gait is None:
        where = Path(args.genome).parent / "config.json"
        try:
            saved = json.loads(where.read_text())
            run = {n: saved[n] for n in names if n in saved} if isinstance(saved, dict) else {}
        except (OSError, ValueError):
            run = {}
    physics, taken, overridden = {}, [], []
    for n in names:
        given = getattr(args, n)
        if given is not None:
            physics[n] = given
            if n in run and run[n] != given:
                overridden.append(f"{n} {shown(run[n])} there, {shown(given)} here")
        elif n in run:
            physics[n] = run[n]
            if run[n] != defaults[n]:
                taken.append(f"{n} {shown(run[n])}")
        else:
            physics[n] = defaults[n]
    if taken:
        print(
            f"fluidfish episode: the genome's run ({where}) had {', '.join(taken)}: "
            "the episode runs in it (a flag overrides)",
            file=sys.stderr,
            flush=True,
        )
    if overridden:
        print(
            f"fluidfish episode: note: not the physics the genome evolved in ({where}): "
            + "; ".join(overridden),
            file=sys.stderr,
            flush=True,
        )
    return physics


def cmd_episode(args) -> int:
    """Run one episode in-process; write its trajectory CSV; print one JSON line."""
    from evolution_node.evaluator import run_episode
    from fluid_sim_node import ConfigError, SimConfig, open_world
    from fluidfish_lab.analysis.rhythm import joint_rhythm

    if args.gait is not None and args.genome is not None:
        raise UserError("--gait and --genome are alternatives: give one")
    physics = episode_physics(args, SimConfig)
    counted = with_body_joints(physics, args.joints).get("joints", args.joints)  # --body's
    joints, genome, desc = resolve_genome(args.genome or "zeros", counted)
    try:
        sim = SimConfig(
            **physics | {"body_density": args.body_density or None}, joints=joints, batch_size=1
        )
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    controller = _controller(args.gait, joints, genome, sim)
    if args.gait is not None:
        desc = None
    for flag, value in (("--out", args.out), ("--gif", args.gif)):
        if value is not None:
            out_dir = Path(value).resolve().parent
            if not out_dir.is_dir():
                raise UserError(f"{flag} {value}: folder {out_dir} does not exist")
    with open_world(sim) as world:
        outcome = run_episode(world, controller, args.steps, record=True)
    tr = outcome.trajectory
    if args.out is not None:
        _write_trajectory(args.out, tr, joints)
    if args.gif is not None:
        _write_gif(args.gif, tr, sim, controller.spec if args.gait is not None else desc)
    freq, amp = joint_rhythm(tr.theta[:, 0], sim.time_step)
    print(
        json.dumps(
            {
                "fitness": float(outcome.fitness[0]),
                "distance": float(outcome.distance[0]),
                "steps": args.steps,
                "joints": joints,
                "genome": desc,
                "gait": controller.spec if args.gait is not None else None,
                "fluid_density": sim.fluid_density,
                "body_density": sim.rho_body,
                "drag_model": sim.drag_model,
                "substeps": sim.substeps,
                "engine": sim.engine,
                "max_torque": sim.max_torque,
                "joint_frequency_hz": [round(float(f), 4) for f in freq],
                "joint_amplitude_deg": [round(float(a), 3) for a in amp],
                "out": args.out,
                "gif": args.gif,
            }
        )
    )
    return 0


def _controller(gait: str | None, joints: int, genome, sim):
    """The episode's controller: the open-loop gait `gait` when given, else the network of
    `genome`."""
    from controller_node import GaitError, Network, parse_gait

    if gait is None:
        return Network(joints, genome[None], sim.target_limit_deg)
    try:
        return parse_gait(gait, joints, sim.time_step, limit_deg=sim.target_limit_deg)
    except GaitError as exc:
        raise UserError(str(exc)) from None


def _write_trajectory(out: str, tr, joints: int) -> None:
    """--out: the episode's trajectory as CSV, one row a step, floats as repr (exact)."""
    header = ["t", "x", "y", "z", "vx", "vy", "vz"]
    header += [f"{k}_{i}" for i in range(joints) for k in ("theta", "omega")]
    try:
        with open(out, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for s in range(tr.t.size):
                row = [tr.t[s], *tr.com[s, 0], *tr.com_velocity[s, 0]]
                for i in range(joints):
                    row += [tr.theta[s, 0, i], tr.omega[s, 0, i]]
                w.writerow([repr(float(v)) for v in row])
    except OSError as exc:
        raise UserError(f"cannot write --out {out}: {exc.strerror}") from None


def _write_gif(gif: str, tr, sim, what: str) -> None:
    """--gif: the episode as an animation."""
    from fluidfish_lab.analysis.figures import swim_gif

    try:
        swim_gif(
            tr.body_positions[:, 0],
            tr.body_orientations[:, 0],
            tr.t,
            [size[0] for size in sim.body.sizes],
            lambda t: f"{what}, {sim.fluid_density:g} kg/m^3, t = {t:.2f} s",
            Path(gif),
        )
    except OSError as exc:
        raise UserError(f"cannot write --gif {gif}: {exc.strerror}") from None


def register(sub) -> None:
    """Add `episode` to the `fluidfish` subparsers."""
    ep = sub.add_parser("episode", help="run one episode in-process and dump its trajectory")
    from evolution_node.config import EvolutionConfig
    from fluid_sim_node import SimConfig

    for name in RUN_FIELDS:  # the physics a run owns, as the simulator declares it
        if name != "joints":  # not given: the genome's run's (config.json beside it), else default
            field_flag(ep, SimConfig, name, with_default=False)
    field_flag(
        ep, SimConfig, "joints", with_default=False, note="; a genome file's own when not given"
    )
    field_flag(ep, EvolutionConfig, "steps")
    ep.add_argument(
        "--genome", default=None, help="zeros | random[:SEED] | FILE.json (default zeros)"
    )
    ep.add_argument(
        "--gait",
        default=None,
        help="open loop instead of a network: sine:FREQ:PHASE_DEG[:AMP_DEG] "
        "(joint j: AMP sin(2 pi FREQ t - j PHASE)) or stroke:FREQ:RATIO[:AMP_DEG] (last joint; "
        "RATIO = bend time / unbend time)",
    )
    ep.add_argument(
        "--out",
        default=None,
        help="trajectory CSV (t,x,y,z,vx,vy,vz,theta_i,omega_i for joint i from 0)",
    )
    ep.add_argument(
        "--gif",
        default=None,
        help="the fish swimming, side view, as an animated GIF (head orange)",
    )
    ep.set_defaults(func=cmd_episode)
