"""The paper's experiment grid: conditions, trials and their seeds (pure; no disk, no runs).

A condition is (fluid density, joints, algorithm, drag model), named e.g. `rho998.2-j2`,
`rho998.2-j2-cmaes`, `rho998.2-j2-paper`. Trial k of every condition is seeded from the
experiment seed and k alone (common random numbers across conditions).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fluid_sim_node.config import PAPER_DENSITIES, WATER_DENSITY, ConfigError, SimConfig

__all__ = [
    "KINDS",
    "LIMIT_TORQUES",
    "LIMIT_SPEEDS",
    "LIMIT_SPEED_TORQUES",
    "OPTIMISERS",
    "LEARNERS",
    "ExperimentError",
    "Variant",
    "VARIANTS",
    "VARIANT_NAMES",
    "Condition",
    "conditions",
    "check_variants",
    "trial_seed",
    "TrialSpec",
    "RobustnessVariant",
    "ROBUSTNESS",
    "ROBUSTNESS_SCALE",
    "robustness_variant",
]

KINDS = ("density", "topology", "all", "optimisers", "limits", "controls", "bodies")

#: The ask/tell optimisers of the `optimisers` experiment (evolution_node.optim), and the learner
#: it adds with ppo=True (fluidfish_lab.experiment.ppo, through the Gymnasium vector env).
OPTIMISERS = ("rcga", "cmaes", "ars", "openes")
LEARNERS = ("ppo",)


class ExperimentError(RuntimeError):
    """An experiment folder or request that cannot be used; the message says why."""


#: Episode length, s: the paper's 300 control steps at 60 Hz; a faster control rate keeps it.
EPISODE_SECONDS = 5.0
#: Engine steps per second of every condition (the simulator's 4 substeps at 60 Hz): a control
#: rate variant changes how often the network acts, not the physics' resolution.
ENGINE_RATE = 240.0


@dataclass(frozen=True)
class Variant:
    """One physics setting an experiment changes from the default in every condition (the
    sensitivity and robustness studies of the claims): its `fluidfish experiment` flag, what it
    means, and the suffix it adds to the condition's folder name ("-tau0.02")."""

    name: str
    suffix: str
    unit: str
    help: str


#: The variants, in the order of their folder-name suffixes. A new one needs its line here and
#: its mapping onto the simulator's settings in `Condition.physics`.
VARIANTS = (
    Variant(
        "total_torque",
        "tau",
        "N_M",
        "every fish's joints share this torque limit evenly, N m (0.02: 0.01 per joint for 2 "
        "joints, 0.004 for 5); default: every joint has the simulator's 0.01 N m",
    ),
    Variant(
        "joint_torque",
        "tj",
        "N_M",
        "every joint's torque limit, N m (default the simulator's 0.01; the limits experiment "
        "sweeps it)",
    ),
    Variant(
        "max_joint_speed",
        "wmax",
        "RAD_S",
        "the servo's joint speed cap, rad/s (default 12; 1000 = none: the servo's gain "
        "commands at most 31 rad/s)",
    ),
    Variant(
        "control_rate",
        "hz",
        "HZ",
        "the network's control rate, Hz (default the paper's 60); the episode stays 5 s "
        "(300 steps at 60 Hz) and the engine step 1/240 s",
    ),
    Variant(
        "skin_friction",
        "cf",
        "C_F",
        "tangential skin friction on every face, coefficient C_f (default 0: pressure drag "
        "only; a flat plate at Re 1e4 has about 0.01)",
    ),
    Variant(
        "added_mass",
        "am",
        "C_A",
        "the fluid the plates carry, as a multiple of strip theory's added mass (default 0: "
        "none, as in the paper; 1: strip theory); engine mujoco",
    ),
)
VARIANT_NAMES = tuple(v.name for v in VARIANTS)


@dataclass(frozen=True)
class RobustnessVariant:
    """One row of the robustness study (REPLICATION.md, "Robustness"): the paper's grid (kind
    `all`) at ROBUSTNESS_SCALE under other physics. Declared once: `fluidfish experiment
    robustness --variant NAME` runs it, `make robustness-NAME` and `make robustness` are made
    from the list, and the report's rows take their labels from here."""

    name: str
    #: what the row changes, as the robustness table says it
    label: str
    #: the experiment's settings it sets: `drag_model`, or a VARIANTS name, and its value
    settings: tuple = ()
    #: its label in the table of the limit sweeps (the speed cap and the control rate), if it
    #: is one of them
    short: str = ""
    #: the make target that runs it when it is not `make robustness-NAME` (runs of its own)
    made_by: str = ""


ROBUSTNESS = (
    RobustnessVariant(
        "default",
        "the default physics (the grid's first 10 trials)",
        short="speed cap 12 rad/s, control at 60 Hz (the default)",
    ),
    RobustnessVariant(
        "mujoco-box", "MuJoCo's inertia-box fluid model", (("drag_model", "mujoco-box"),)
    ),
    RobustnessVariant(
        "wmax24",
        "joint speed cap 24 rad/s (default 12)",
        (("max_joint_speed", 24.0),),
        "speed cap 24 rad/s",
    ),
    RobustnessVariant(
        "hz120",
        "control at 120 Hz (default 60)",
        (("control_rate", 120.0),),
        "control at 120 Hz",
    ),
    RobustnessVariant(
        "mujoco-ellipsoid",
        "MuJoCo's ellipsoid fluid model (lift, added-mass terms)",
        (("drag_model", "mujoco-ellipsoid"),),
    ),
    RobustnessVariant(
        "wmax6", "joint speed cap 6 rad/s", (("max_joint_speed", 6.0),), "speed cap 6 rad/s"
    ),
    RobustnessVariant(
        "wmax1000",
        "no joint speed cap (1000 rad/s)",
        (("max_joint_speed", 1000.0),),
        "no speed cap (1000 rad/s)",
    ),
    RobustnessVariant(
        "cf0.013",
        "skin friction C_f = 0.013 (Blasius, Re = 10^4)",
        (("skin_friction", 0.013),),
    ),
    RobustnessVariant(
        "am1", "the plates' added mass, strip theory's (C_a = 1)", (("added_mass", 1.0),)
    ),
    RobustnessVariant(
        "tau0.02",
        "the torque shared, 0.02 N m a fish (default 0.01 N m a joint)",
        (("total_torque", 0.02),),
        made_by="make replication-sensitivity",
    ),
)
#: Each robustness variant's scale: 10 trials of the paper's 250 generations x 30.
ROBUSTNESS_SCALE = {"trials": 10, "generations": 250, "population": 30}


def robustness_variant(name: str) -> RobustnessVariant:
    """The robustness variant NAME (ExperimentError in one line naming them all)."""
    for v in ROBUSTNESS:
        if v.name == name:
            return v
    raise ExperimentError(
        f"no robustness variant {name!r}; they are {', '.join(v.name for v in ROBUSTNESS)}"
    )


#: The limits experiment (docs/replication/RULES.md section 6): each joint's torque limit, N m,
#: from one that binds in every fluid (1e-5: a 2-joint fish in air then has water's default
#: torque per unit of density) to one that binds in none (10: in water the air's default per unit
#: of density), at the simulator's speed cap across the six densities; and the speed cap, rad/s
#: (1000: none), against three of those torques in air and in water. With the body as dense as
#: the fluid, a fish's motion depends on the torque only through tau / rho (the servo commands
#: speeds, and inertia, drag and added buoyancy all scale with rho), so the six densities times
#: five torques sample that ratio over nine decades.
LIMIT_TORQUES = (1e-5, 3e-4, 1e-2, 0.3, 10.0)
LIMIT_SPEEDS = (6.0, 24.0, 1000.0)
LIMIT_SPEED_TORQUES = (3e-4, 1e-2, 0.3)
#: The limits experiment's own variants: a run of it may not set them.
LIMIT_VARIANTS = ("total_torque", "joint_torque", "max_joint_speed")

#: stable-baselines3 PPO's settings that are not its defaults (fluidfish_lab/experiment/ppo.py
#: says why), recorded in every PPO trial's result.json and checked when an experiment resumes.
PPO_SETTINGS = {"gamma": 0.9999, "n_epochs": 10, "minibatches": 10, "reward": "credited"}


def cell(fluid_density, joints: int = 2, **variant) -> str:
    """The folder name of the grid's cell of `fluid_density` (a number, or its text as the
    summaries key it) and `joints`, with any of Condition's other fields: what every report,
    figure and table looks a cell up by."""
    return Condition(float(fluid_density), joints, **variant).name


@dataclass(frozen=True)
class Condition:
    """One cell of the grid: a fluid and a body, the optimiser, the drag law and the engine, and
    the physics variants (None: the default)."""

    fluid_density: float
    joints: int
    algorithm: str = "rcga"
    drag_model: str = "pressure"
    engine: str = "pybullet"  # the experiment's, the same in every cell (not in the name)
    total_torque: float | None = None  # N m over all joints, split evenly
    joint_torque: float | None = None  # N m, each joint's
    max_joint_speed: float | None = None  # rad/s
    control_rate: float | None = None  # Hz
    skin_friction: float | None = None  # C_f
    added_mass: float | None = None  # C_a, a multiple of strip theory's
    #: The paper's literal setting as a PhysX user ran it: its drag law (drag_model "paper"),
    #: one engine step of 1/60 s a control step, and no centre-of-mass law.
    literal: bool = False
    #: The body as URDF text (SimConfig.robot_description; None: the built-in fish of `joints`
    #: equal boxes); the name carries its robot's name.
    body: str | None = None

    @property
    def name(self) -> str:
        extra = "" if self.algorithm == "rcga" else f"-{self.algorithm}"
        extra += "" if self.drag_model == "pressure" else f"-{self.drag_model}"
        extra += "-literal" if self.literal else ""
        extra += "" if self.body is None else f"-{body_name(self.body)}"
        for v in VARIANTS:
            value = getattr(self, v.name)
            extra += "" if value is None else f"-{v.suffix}{value:g}"
        return f"rho{self.fluid_density:g}-j{self.joints}{extra}"

    @property
    def max_torque(self) -> float:
        """The torque limit of each joint, N m."""
        if self.joint_torque is not None:
            return self.joint_torque
        return (
            SimConfig.max_torque if self.total_torque is None else self.total_torque / self.joints
        )

    @property
    def steps(self) -> int:
        """Control steps of an episode: EPISODE_SECONDS at the control rate."""
        return round(EPISODE_SECONDS * self.rate)

    @property
    def rate(self) -> float:
        """The control rate, Hz."""
        return 1.0 / SimConfig.time_step if self.control_rate is None else self.control_rate

    def physics(self) -> dict:
        """The simulator's settings of this condition (SimConfig's names; the rest default)."""
        out = {
            "fluid_density": self.fluid_density,
            "joints": self.joints,
            "drag_model": self.drag_model,
            "engine": self.engine,
            "max_torque": self.max_torque,
        }
        if self.max_joint_speed is not None:
            out["max_joint_speed"] = self.max_joint_speed
        if self.skin_friction is not None:
            out["skin_friction"] = self.skin_friction
        if self.added_mass is not None:
            out["added_mass"] = self.added_mass
        if self.control_rate is not None:
            out["time_step"] = 1.0 / self.control_rate
            out["substeps"] = max(1, round(ENGINE_RATE / self.control_rate))
        if self.literal:
            out["substeps"], out["com_correction"] = 1, False
        if self.body is not None:
            out["robot_description"] = self.body
        return out


def body_name(urdf: str) -> str:
    """A body's name as a condition's folder carries it: its robot's name, letters, digits,
    '_' and '-' only (ExperimentError in one line for a URDF the simulator cannot take)."""
    from fluid_sim_node.body import BodyError, parse_cached

    try:
        name = parse_cached(urdf).name
    except BodyError as exc:
        raise ExperimentError(f"--body: {exc}") from None
    return "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in name)


def _bodies(kind, bodies, algorithm, drag_model, engine, densities, variants) -> list[Condition]:
    """The conditions of URDF bodies: kind `bodies`, the built-in 2-joint fish and each body in
    water; kind `density`, one body across the densities. Another kind takes none."""
    if kind not in ("bodies", "density"):
        raise ExperimentError(f"--body is for the bodies and density experiments, not {kind}")
    if not bodies:
        raise ExperimentError("experiment bodies needs --body FILE (one or more URDF files)")
    if kind == "density" and len(bodies) > 1:
        raise ExperimentError("experiment density takes one --body (the fish of every fluid)")
    names = [body_name(b) for b in bodies]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ExperimentError(f"two bodies are named {twice[0]}; a robot's name names its cells")
    out = []
    for text in bodies:
        try:
            joints = SimConfig(engine=engine).with_body(text).joints
        except ConfigError as exc:
            raise ExperimentError(f"--body: {exc}") from None
        rhos = [WATER_DENSITY] if kind == "bodies" else (densities or PAPER_DENSITIES)
        out += [
            Condition(float(rho), joints, algorithm, drag_model, engine, body=text, **variants)
            for rho in rhos
        ]
    if kind == "bodies":  # the reference: the built-in fish
        out.insert(0, Condition(WATER_DENSITY, 2, algorithm, drag_model, engine, **variants))
    return out


def check_variants(variants: dict, engine: str = "pybullet", drag_model: str = "pressure") -> None:
    """ExperimentError naming the first variant value that no simulator of `engine` takes."""
    for v in VARIANTS:
        value = variants.get(v.name)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
            raise ExperimentError(f"{v.name} must be a number >= 0, got {value!r}")
    if variants.get("total_torque") is not None and variants.get("joint_torque") is not None:
        raise ExperimentError("give total_torque or joint_torque, not both")
    rate = variants.get("control_rate")
    if rate is not None and not (1.0 <= rate <= ENGINE_RATE and ENGINE_RATE / rate % 1 == 0):
        raise ExperimentError(
            f"control_rate must divide the engine's {ENGINE_RATE:g} Hz (e.g. 30, 60, 120, 240), "
            f"got {rate!r}"
        )
    try:
        SimConfig(
            **Condition(
                WATER_DENSITY, 2, drag_model=drag_model, engine=engine, **variants
            ).physics()
        )
    except ConfigError as exc:
        raise ExperimentError(str(exc)) from None


def conditions(
    kind: str,
    algorithm: str = "rcga",
    drag_model: str = "pressure",
    baselines: bool = False,
    densities=None,
    engine: str = "pybullet",
    ppo: bool = False,
    bodies=None,
    **variants,
) -> list[Condition]:
    """The grid of `kind`: density (Table 3, 2 joints; or `densities`), topology (2, 3, 5 joints
    in water), all (both, sharing 2 joints in water), limits (LIMIT_TORQUES x the densities,
    LIMIT_SPEEDS x LIMIT_SPEED_TORQUES in air and water; 2 joints), controls (random search in
    air and water, the paper's literal setting across the densities) or optimisers (water,
    2 joints, under each of OPTIMISERS; ppo adds PPO). baselines adds CMA-ES (or RCGA, if the
    grid runs CMA-ES) and the paper's literal drag law (eq. 2) in water with 2 joints.
    variants (VARIANTS' names, None = the default): the physics every condition changes, e.g.
    total_torque=0.02 (N m shared evenly by every fish's joints)."""
    if kind not in KINDS:
        raise ExperimentError(f"experiment must be one of {', '.join(KINDS)}, got {kind!r}")
    unknown = sorted(set(variants) - set(VARIANT_NAMES))
    if unknown:
        raise ExperimentError(f"unknown physics variant(s) {', '.join(unknown)}")
    check_variants(variants, engine, drag_model)
    water = WATER_DENSITY
    out = []
    if bodies or kind == "bodies":
        out += _bodies(kind, bodies, algorithm, drag_model, engine, densities, variants)
    elif kind in ("density", "all"):
        out += [
            Condition(float(rho), 2, algorithm, drag_model, engine, **variants)
            for rho in (densities or PAPER_DENSITIES)
        ]
    if kind in ("topology", "all"):
        out += [Condition(water, n, algorithm, drag_model, engine, **variants) for n in (2, 3, 5)]
    if kind == "limits":
        out += _limits(algorithm, drag_model, engine, densities, variants)
    if kind == "controls":
        out += _controls(algorithm, drag_model, engine, densities, variants)
    if kind == "optimisers":
        if ppo and any(v is not None for v in variants.values()):
            raise ExperimentError(
                "ppo runs the Gymnasium environment's physics, which has no physics variants; "
                "run the optimisers with PPO under the default physics"
            )
        out += [
            Condition(water, 2, a, drag_model, engine, **variants)
            for a in OPTIMISERS + (LEARNERS if ppo else ())
        ]
    elif ppo:
        raise ExperimentError("ppo is a condition of the optimisers experiment only")
    if baselines:
        out += _baselines(algorithm, drag_model, engine, variants)
    seen, unique = set(), []
    for c in out:
        if c not in seen:
            seen.add(c)
            unique.append(c)
    return unique


def _limits(algorithm, drag_model, engine, densities, variants) -> list[Condition]:
    """The limits experiment: LIMIT_TORQUES x the densities, LIMIT_SPEEDS x
    LIMIT_SPEED_TORQUES in air and water (2 joints)."""
    water = WATER_DENSITY
    given = [name for name in LIMIT_VARIANTS if variants.get(name) is not None]
    if given:
        raise ExperimentError(
            f"the limits experiment sweeps the torque and the speed cap itself; drop "
            f"--{given[0].replace('_', '-')}"
        )
    rest = {k: v for k, v in variants.items() if k not in LIMIT_VARIANTS}
    out = [
        Condition(float(rho), 2, algorithm, drag_model, engine, joint_torque=t, **rest)
        for t in LIMIT_TORQUES
        for rho in (densities or PAPER_DENSITIES)
    ]
    out += [
        Condition(
            float(rho),
            2,
            algorithm,
            drag_model,
            engine,
            joint_torque=t,
            max_joint_speed=w,
            **rest,
        )
        for w in LIMIT_SPEEDS
        for t in LIMIT_SPEED_TORQUES
        for rho in (PAPER_DENSITIES[0], water)
    ]
    return out


def _controls(algorithm, drag_model, engine, densities, variants) -> list[Condition]:
    """The controls: random search in air and water, the paper's literal setting across the
    densities."""
    water = WATER_DENSITY
    # Random search of the RCGA's budget in air and water (claim 4b), and the paper's
    # literal setting across the densities (does evolution exploit its integrator?).
    out = [
        Condition(rho, 2, "random", drag_model, engine, **variants)
        for rho in (PAPER_DENSITIES[0], water)
    ]
    out += [
        Condition(float(rho), 2, algorithm, "paper", engine, literal=True, **variants)
        for rho in (densities or PAPER_DENSITIES)
    ]
    return out


def _baselines(algorithm, drag_model, engine, variants) -> list[Condition]:
    """The other optimiser and the paper's literal drag law (eq. 2), in water, 2 joints."""
    water = WATER_DENSITY
    other = "cmaes" if algorithm == "rcga" else "rcga"
    return [
        Condition(water, 2, other, drag_model, engine, **variants),
        Condition(
            water,
            2,
            algorithm,
            "paper" if drag_model != "paper" else "pressure",
            engine,
            **variants,
        ),
    ]


def trial_seed(experiment_seed: int, index: int) -> int:
    """The seed of trial `index`: from the experiment seed and the index only."""
    return int(
        np.random.SeedSequence([int(experiment_seed), int(index)]).generate_state(1)[0]
        % (2**31 - 1)
    )


@dataclass(frozen=True)
class TrialSpec:
    """Everything a worker process needs to run (or continue) one trial."""

    folder: str
    condition: Condition
    index: int
    seed: int
    generations: int
    population: int
    steps: int = 300
    via_ros: bool = False
    #: Threads of the trial's evaluator (the compiled MuJoCo world only; results do not depend
    #: on it): `fluidfish experiment` chooses them with the processes (`pool.cores_per_trial`).
    threads: int = 1
