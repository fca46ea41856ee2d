"""A body as data: a URDF of box links joined in one serial chain by revolute joints.

`fish_urdf(config)` writes the built-in fish (SimConfig's n + 1 equal boxes, head towards +x,
hinges about the body's y axis) as a URDF; `parse_urdf(text)` reads any such chain back into
a `Body`, refusing in one line, naming the element, what the fluid model and the servo cannot
take: a joint other than revolute, a tree that branches (or several roots), a collision geometry
other than one box (the physics is the collision geometry's; a visual may be anything), a
missing or non-positive size, joint limits beyond the servo's reach, a file that
is not URDF.

Masses and inertias. The paper sets the body's density equal to the fluid's, and the
simulator's `body_density` rule stands: by default a link's mass is that density times its
box's volume, its inertia a uniform box's. A URDF's own `<inertial>` is then only checked:
`Body.inertial_notes(density)` names every link whose stated mass differs from the density's
by more than 1 %. Built-in fish carry the masses the rule gives, so their notes are empty.

Frames: each link's frame sits at the joint that begins it (the root's at its own box's front
end); its box lies along -x from there (the tail side), centred at (-length / 2, 0, 0), and the
joint to the next link sits at the box's rear end, (-length, 0, 0). The axis of every joint of
the built-in fish is +y (the body bends up and down)."""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

__all__ = [
    "Box",
    "Hinge",
    "Body",
    "BodyError",
    "fish_urdf",
    "parse_urdf",
    "parse_cached",
    "shown",
]

#: Relative mismatch of a URDF's stated mass against the body density's beyond which it is named.
MASS_TOLERANCE = 0.01


class BodyError(ValueError):
    """A body the simulator cannot take; the message names the element and why, in one line."""


@dataclass(frozen=True)
class Box:
    """A link: its name, its box's size (x, y, z) in m, the box's centre in the link's frame, and
    the mass its `<inertial>` states (None without one)."""

    name: str
    size: tuple[float, float, float]
    centre: tuple[float, float, float]
    stated_mass: float | None = None

    @property
    def volume(self) -> float:
        return self.size[0] * self.size[1] * self.size[2]


@dataclass(frozen=True)
class Hinge:
    """A revolute joint of the chain: parent and child link, its origin in the parent's frame,
    its unit axis, its limits (rad), effort (N m) and velocity (rad/s)."""

    name: str
    parent: str
    child: str
    origin: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float
    effort: float
    velocity: float


@dataclass(frozen=True)
class Body:
    """A serial chain: links from the root (the head) to the tail, joints between them."""

    name: str
    links: tuple[Box, ...]
    joints: tuple[Hinge, ...]

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def sizes(self) -> list[tuple[float, float, float]]:
        """Each link's box (x, y, z), m, head first."""
        return [link.size for link in self.links]

    @property
    def uniform(self) -> bool:
        """Whether every box is the same (the built-in fish): the engines then run today's
        arithmetic of equal boxes, bit for bit."""
        return all(link.size == self.links[0].size for link in self.links)

    def check_engine_chain(self) -> None:
        """BodyError in one line for a chain the engines cannot build: each box must lie along
        -x from its link's frame (centred at (-length / 2, 0, 0)), each joint sit at its
        parent's rear end ((-length, 0, 0)) and turn about +y (the body bends in one plane: the
        engines' centre-of-mass law follows that chain's kinematics)."""
        for link in self.links:
            want = (-link.size[0] / 2, 0.0, 0.0)
            if not _near(link.centre, want):
                raise BodyError(
                    f"link {link.name}: its box is centred at {_xyz(link.centre)}, not "
                    f"{_xyz(want)}; the engines take boxes laid head to tail along -x from "
                    "their joint"
                )
        for parent, j in zip(self.links, self.joints):
            want = (-parent.size[0], 0.0, 0.0)
            if not _near(j.origin, want):
                raise BodyError(
                    f"joint {j.name}: its origin {_xyz(j.origin)} is not link {parent.name}'s "
                    f"rear end {_xyz(want)}; the engines take boxes joined end to end"
                )
            if not _near(j.axis, (0.0, 1.0, 0.0)):
                raise BodyError(
                    f"joint {j.name}: axis {_xyz(j.axis)}; the engines take hinges about +y "
                    "(0 1 0): the flat fish bends in one plane"
                )
        if not self.joints:
            raise BodyError(f"body {self.name}: no joints; a fish needs at least one hinge")

    def masses(self, density: float) -> list[float]:
        """Each link's mass by the body-density rule, kg."""
        return [density * link.volume for link in self.links]

    def inertial_notes(self, density: float) -> list[str]:
        """One line per link whose URDF `<inertial>` mass differs from the density's by more
        than MASS_TOLERANCE (the density's is used)."""
        notes = []
        for link, mass in zip(self.links, self.masses(density)):
            if (
                link.stated_mass is not None
                and abs(link.stated_mass - mass) > MASS_TOLERANCE * mass
            ):
                notes.append(
                    f"link {link.name}: its <inertial> mass {link.stated_mass:g} kg is not the "
                    f"body density's {mass:.6g} kg ({density:g} kg/m^3 x {link.volume:.6g} m^3); "
                    "the density's is used"
                )
        return notes


def fish_urdf(config, name: str = "fluidfish") -> str:
    """The built-in fish of `config` (a SimConfig) as a URDF: n + 1 boxes of body_length /
    (n + 1) x body_width x body_thickness, masses from the body density, each joint's limits the
    servo's target limit, its effort the torque limit and its velocity the speed cap."""
    n = config.joints
    sx, sy, sz = config.box_size
    mass = config.rho_body * sx * sy * sz
    ixx, iyy, izz = (mass / 12.0 * (b * b + c * c) for b, c in ((sy, sz), (sx, sz), (sx, sy)))
    limit = math.radians(config.target_limit_deg)
    effort = config.torque_limit
    out = ["<?xml version='1.0'?>", f'<robot name="{name}">']
    for k in range(n + 1):
        box = f'<box size="{sx!r} {sy!r} {sz!r}"/>'
        centre = f'<origin xyz="{-sx / 2!r} 0 0" rpy="0 0 0"/>'
        out += [
            f'  <link name="body{k}">',
            "    <inertial>",
            f"      {centre}",
            f'      <mass value="{mass!r}"/>',
            f'      <inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" izz="{izz!r}"/>',
            "    </inertial>",
            f"    <visual>{centre}<geometry>{box}</geometry></visual>",
            f"    <collision>{centre}<geometry>{box}</geometry></collision>",
            "  </link>",
        ]
    for j in range(n):
        out += [
            f'  <joint name="joint{j}" type="revolute">',
            f'    <parent link="body{j}"/>',
            f'    <child link="body{j + 1}"/>',
            f'    <origin xyz="{-sx!r} 0 0" rpy="0 0 0"/>',
            '    <axis xyz="0 1 0"/>',
            f'    <limit lower="{-limit!r}" upper="{limit!r}" effort="{effort!r}" '
            f'velocity="{config.max_joint_speed!r}"/>',
            "  </joint>",
        ]
    out.append("</robot>")
    return "\n".join(out) + "\n"


#: How far (m, or a unit axis's components) a URDF's numbers may sit from the chain the engines
#: build and still be that chain (a decimal that is not exactly binary).
GEOMETRY_TOLERANCE = 1e-9


def _near(a, b) -> bool:
    return all(abs(x - y) <= GEOMETRY_TOLERANCE for x, y in zip(a, b))


def _xyz(v) -> str:
    return "(" + " ".join(f"{x:g}" for x in v) + ")"


def _numbers(text: str | None, count: int, where: str, default=None) -> tuple[float, ...]:
    if text is None:
        if default is None:
            raise BodyError(f"{where} is missing")
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise BodyError(f"{where} {text!r} is not {count} numbers") from None
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise BodyError(f"{where} {text!r} is not {count} finite numbers")
    return values


def _origin(element, where: str) -> tuple[float, float, float]:
    """The xyz of an `<origin>` (rpy must be zero: the chain's frames stay aligned)."""
    origin = element.find("origin")
    if origin is None:
        return (0.0, 0.0, 0.0)
    rpy = _numbers(origin.get("rpy"), 3, f"{where} <origin rpy>", (0.0, 0.0, 0.0))
    if any(abs(a) > 1e-12 for a in rpy):
        raise BodyError(
            f"{where} <origin rpy> {origin.get('rpy')!r}: rotated frames are not taken"
        )
    return _numbers(origin.get("xyz"), 3, f"{where} <origin xyz>", (0.0, 0.0, 0.0))


def _link(element) -> Box:
    name = element.get("name")
    if not name:
        raise BodyError("a <link> has no name")
    # The physics is the collision geometry's (as every engine reads a URDF); a visual is for
    # the eye and may be anything.
    parts = element.findall("collision")
    if len(parts) != 1:
        raise BodyError(
            f"link {name}: {len(parts)} <collision> elements; one box is needed (the fluid acts "
            "on the collision geometry)"
        )
    shapes = [child for g in parts[0] if g.tag == "geometry" for child in g]
    if len(shapes) != 1:
        raise BodyError(f"link {name}: its <collision> holds {len(shapes)} geometries, not a box")
    if shapes[0].tag != "box":
        raise BodyError(
            f"link {name}: a {shapes[0].tag} geometry; the fluid model takes boxes only"
        )
    size = _numbers(shapes[0].get("size"), 3, f"link {name} <box size>")
    if any(s <= 0 for s in size):
        raise BodyError(f"link {name}: box size {shapes[0].get('size')!r} is not positive")
    centre = _origin(parts[0], f"link {name}")
    mass = None
    inertial = element.find("inertial")
    if inertial is not None and inertial.find("mass") is not None:
        (mass,) = _numbers(inertial.find("mass").get("value"), 1, f"link {name} <mass value>")
        if mass <= 0:
            raise BodyError(f"link {name}: <mass value> {mass:g} is not positive")
    return Box(name, size, centre, mass)


def _joint(element, reach: float) -> Hinge:
    name = element.get("name")
    if not name:
        raise BodyError("a <joint> has no name")
    kind = element.get("type")
    if kind != "revolute":
        raise BodyError(
            f"joint {name}: type {kind!r}; only revolute joints (hinges with limits) are taken"
        )
    ends = []
    for tag in ("parent", "child"):
        e = element.find(tag)
        if e is None or not e.get("link"):
            raise BodyError(f"joint {name}: no <{tag} link=...>")
        ends.append(e.get("link"))
    axis = _numbers(
        element.find("axis").get("xyz") if element.find("axis") is not None else None,
        3,
        f"joint {name} <axis xyz>",
        (1.0, 0.0, 0.0),
    )
    norm = math.sqrt(sum(a * a for a in axis))
    if norm < 1e-12:
        raise BodyError(f"joint {name}: <axis xyz> is zero")
    limit = element.find("limit")
    if limit is None:
        raise BodyError(f"joint {name}: no <limit> (a revolute joint needs one)")
    values = {}
    for key in ("lower", "upper", "effort", "velocity"):
        (values[key],) = _numbers(limit.get(key), 1, f"joint {name} <limit {key}>")
    if not values["lower"] < values["upper"]:
        raise BodyError(
            f"joint {name}: <limit> lower {values['lower']:g} >= upper {values['upper']:g}"
        )
    if values["lower"] < -reach - 1e-9 or values["upper"] > reach + 1e-9:
        raise BodyError(
            f"joint {name}: limits [{values['lower']:g}, {values['upper']:g}] rad go beyond the "
            f"servo's reach, +-{reach:.6g} rad (its target limit)"
        )
    if values["effort"] < 0:
        raise BodyError(f"joint {name}: <limit effort> {values['effort']:g} is negative")
    if values["velocity"] <= 0:
        raise BodyError(f"joint {name}: <limit velocity> {values['velocity']:g} is not positive")
    return Hinge(
        name,
        ends[0],
        ends[1],
        _origin(element, f"joint {name}"),
        tuple(a / norm for a in axis),
        values["lower"],
        values["upper"],
        values["effort"],
        values["velocity"],
    )


def parse_urdf(text: str, target_limit_deg: float = 30.0) -> Body:
    """The chain a URDF describes, root (head) first; BodyError in one line for what the
    simulator cannot take (module docstring)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise BodyError(f"not a URDF: the XML does not parse ({exc})") from None
    if root.tag != "robot":
        raise BodyError(f"not a URDF: the root element is <{root.tag}>, not <robot>")
    links = {}
    for element in root.findall("link"):
        link = _link(element)
        if link.name in links:
            raise BodyError(f"link {link.name}: named twice")
        links[link.name] = link
    if not links:
        raise BodyError("the URDF has no <link>")
    reach = math.radians(target_limit_deg)
    joints = [_joint(e, reach) for e in root.findall("joint")]
    children: dict[str, Hinge] = {}
    for j in joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise BodyError(f"joint {j.name}: no link named {end!r}")
        if j.parent in children:
            raise BodyError(
                f"link {j.parent}: two joints leave it ({children[j.parent].name}, {j.name}); "
                "the body must be one chain, not a tree that branches"
            )
        children[j.parent] = j
    roots = sorted(set(links) - {j.child for j in joints})
    if len(roots) != 1:
        raise BodyError(
            f"the links form {len(roots)} chains (roots {', '.join(roots) or 'none'}); the body "
            "must be one"
        )
    order, chain = [roots[0]], []
    while order[-1] in children:
        j = children[order[-1]]
        if j.child in order:
            raise BodyError(f"joint {j.name}: the chain closes on link {j.child}")
        chain.append(j)
        order.append(j.child)
    if len(order) != len(links):
        raise BodyError(
            f"links {', '.join(sorted(set(links) - set(order)))} are not on the chain from "
            f"{roots[0]}"
        )
    return Body(root.get("name") or "body", tuple(links[n] for n in order), tuple(chain))


@functools.lru_cache(maxsize=64)
def parse_cached(text: str, target_limit_deg: float = 30.0) -> Body:
    """`parse_urdf`, remembered for the texts a process meets again (a config is validated
    every time it is copied)."""
    return parse_urdf(text, target_limit_deg)


def shown(value) -> str:
    """A setting as a one-line message names it: a URDF's text by its robot's name (a message
    never holds a whole file), a list item by item, anything else as Python writes it."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(shown(v) for v in value) + "]"
    if isinstance(value, str) and value.lstrip().startswith("<"):
        try:
            return f"(the URDF of body {parse_cached(value).name})"
        except BodyError:
            return "(a URDF)"
    return repr(value)
