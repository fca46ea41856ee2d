"""`fluidfish body`: a body as data (fluid_sim_node/body.py). `body urdf` prints the built-in
fish of the given settings as a URDF; `body check FILE` reads a URDF as the simulator would and
prints its chain, or says in one line what it cannot take."""

from __future__ import annotations

from pathlib import Path

from .common import UserError, field_flag

__all__ = ["register", "cmd_body_urdf", "cmd_body_check"]

#: The settings of the built-in fish that its URDF holds.
FISH_FIELDS = (
    "joints",
    "body_length",
    "body_width",
    "body_thickness",
    "fluid_density",
    "body_density",
    "max_torque",
    "max_joint_speed",
    "target_limit_deg",
)


def cmd_body_urdf(args) -> int:
    from fluid_sim_node import SimConfig
    from fluid_sim_node.body import fish_urdf
    from fluidfish.params import ConfigError

    given = {k: getattr(args, k) for k in FISH_FIELDS if getattr(args, k) is not None}
    try:
        config = SimConfig(**given)
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    print(fish_urdf(config), end="")
    return 0


def cmd_body_check(args) -> int:
    from fluid_sim_node import SimConfig
    from fluid_sim_node.body import BodyError, parse_urdf

    path = Path(args.file)
    try:
        text = path.read_text()
    except OSError as exc:
        raise UserError(f"{path}: {exc.strerror or exc}") from None
    try:
        body = parse_urdf(text, SimConfig.target_limit_deg)
        body.check_engine_chain()
    except BodyError as exc:
        raise UserError(f"{path}: {exc}") from None
    density = args.body_density or args.fluid_density or SimConfig.fluid_density
    print(f"{path}: body {body.name}, {len(body.links)} box links, {len(body.joints)} hinges")
    for link, mass in zip(body.links, body.masses(density)):
        sx, sy, sz = link.size
        print(
            f"  link {link.name}: box {sx:g} x {sy:g} x {sz:g} m, {mass:.6g} kg at "
            f"{density:g} kg/m^3"
        )
    for j in body.joints:
        print(
            f"  joint {j.name}: {j.parent} -> {j.child}, axis "
            f"{' '.join(f'{a:g}' for a in j.axis)}, [{j.lower:g}, {j.upper:g}] rad, "
            f"{j.effort:g} N m, {j.velocity:g} rad/s"
        )
    for note in body.inertial_notes(density):
        print(f"  note: {note}")
    return 0


def register(sub) -> None:
    """Add `body` (its verbs `urdf` and `check`) to the `fluidfish` subparsers."""
    from fluid_sim_node import SimConfig

    bo = sub.add_parser("body", help="a body as data: the built-in fish as a URDF, a URDF checked")
    verbs = bo.add_subparsers(dest="verb", required=True, parser_class=type(bo))
    urdf = verbs.add_parser("urdf", help="print the built-in fish of these settings as a URDF")
    for name in FISH_FIELDS:
        field_flag(urdf, SimConfig, name, with_default=False)
    urdf.set_defaults(func=cmd_body_urdf)
    check = verbs.add_parser(
        "check", help="read a URDF as the simulator would: its chain, or what it cannot take"
    )
    check.add_argument("file", help="the URDF file")
    field_flag(check, SimConfig, "fluid_density", with_default=False, note=" (for the masses)")
    field_flag(check, SimConfig, "body_density", with_default=False, note=" (for the masses)")
    check.set_defaults(func=cmd_body_check)
