"""Parameters of the simulator core (and, mirrored 1:1, of the `fluid_sim` ROS node)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from fluidfish.params import ConfigError, check_fields, param_field, run_fields

from .body import Body, BodyError, fish_urdf, parse_cached

__all__ = [
    "SimConfig",
    "SimNodeConfig",
    "ConfigError",
    "PAPER_DENSITIES",
    "DRAG_MODELS",
    "MUJOCO_FLUID_MODELS",
    "ENGINES",
    "WATER_DENSITY",
    "PHYSICS_VERSION",
    "RUN_FIELDS",
    "RUN_NODE_FIELDS",
]

#: The physics a trajectory was made with; bags and results record it, and a re-simulation under
#: another version says so instead of reporting a deviation. 1: paper/faces drag, one engine step
#: per control step. 2: pressure law (default), substeps, centre of mass on Newton's law.
PHYSICS_VERSION = 2

#: The paper's six fluids (Table 3), kg/m^3: air ... water.
PAPER_DENSITIES = (1.2, 200.0, 400.0, 600.0, 800.0, 998.2)
WATER_DENSITY = 998.2
DRAG_MODELS = ("pressure", "paper", "mujoco-box", "mujoco-ellipsoid")
#: The drag models that are MuJoCo's own fluid models, computed by the engine (the MuJoCo world
#: only): its inertia-box model and its ellipsoid model (fluid.py's docstring says how they are
#: set up as the paper's fluid).
MUJOCO_FLUID_MODELS = ("mujoco-box", "mujoco-ellipsoid")
#: The physics engines a world can run on: the same fish, fluid law, servo law and centre-of-mass
#: law (docs/model.md, "Two engines"); MuJoCo holds the batch in numpy arrays and runs several
#: times faster.
ENGINES = ("pybullet", "mujoco")


#: Largest world one simulator builds: measured on a 2-core machine, 6 000 bodies (1 000 fish x
#: 6 boxes) build in 4.4 s and 150 MB, and the cost grows faster than linearly (10 000 fish x 21
#: boxes took minutes and 1.6 GB, uninterruptible inside PyBullet).
MAX_BODIES = 10_000


@dataclass(frozen=True)
class SimConfig:
    """Everything the fluid simulator takes. Defaults: the paper where it says, ours elsewhere.

    The fish is n = `joints` hinge actuators joining n+1 equal flat boxes laid head (+x) to
    tail; the body's total length, width and thickness stay fixed when n changes (paper
    "keeping the total length"). The hinge axis is the body's y axis, so the body bends up and
    down (flat fish). Body size, torque and speed limits are not in the paper: ours are a
    30 cm x 10 cm x 1 cm plate, a torque limit that binds in water but not in air, and a joint
    speed limit of a fast real servo.
    """

    fluid_density: float = param_field(
        WATER_DENSITY, "fluid density rho, kg/m^3 (paper: 1.2 ... 998.2)", (1e-6, 1e5), run=True
    )
    body_density: float | None = param_field(
        None, "body density, kg/m^3; 0 or unset = the fluid's (neutral)", (0.0, 1e5), run=True
    )
    drag_coefficient: float = param_field(
        1.5, "drag coefficient C_D of a box (paper 1.5)", (1e-6, 100.0)
    )
    drag_model: str = param_field(
        "pressure",
        "drag model: pressure (normal pressure per face patch), paper "
        "(eq. 2 literally, along -v at each COM: the control, it cannot propel), or MuJoCo's "
        "own fluid models on engine mujoco: mujoco-box (inertia box) or mujoco-ellipsoid "
        "(drag, lift, added-mass terms)",
        choices=DRAG_MODELS,
        run=True,
    )
    face_patches: int = param_field(
        2, "pressure model: patches per face edge (k x k per face)", (1, 8)
    )
    skin_friction: float = param_field(
        0.0,
        "pressure model: tangential skin-friction coefficient C_f (0 = off)",
        (0.0, 10.0),
        run=True,
    )
    added_mass: float = param_field(
        0.0,
        "added mass of the plates, as a multiple of strip theory's (each box carries "
        "rho pi w^2/4 per unit length broadside, and the matching rotational terms); 0 = off "
        "(the paper's fluid); engine mujoco",
        (0.0, 10.0),
        run=True,
    )
    gravity: float = param_field(
        9.807, "gravitational acceleration, m/s^2 (paper 9.807)", (0.0, 100.0)
    )
    time_step: float = param_field(
        1.0 / 60.0,
        "control step, s (paper 1/60): control, fitness and records",
        (1e-5, 0.1),
        run=True,
    )
    substeps: int = param_field(
        4,
        "engine steps per control step (fluid forces and servo recomputed each)",
        (1, 64),
        run=True,
    )
    com_correction: bool = param_field(
        True,
        "keep the whole fish's centre of mass on Newton's law each engine step "
        "(removes the joint-coordinate integrator's drift)",
        run=True,
    )
    joints: int = param_field(
        2, "hinge actuators n; the fish has n+1 equal boxes (paper 2; 3 and 5)", (1, 20), run=True
    )
    body_length: float = param_field(0.30, "total length of the fish, m", (1e-3, 100.0))
    body_width: float = param_field(0.10, "width of the fish, m", (1e-3, 100.0))
    body_thickness: float = param_field(0.01, "thickness of the fish, m", (1e-4, 100.0))
    max_torque: float = param_field(
        0.01, "joint torque limit, N m (binds in water, not in air)", (0.0, 1e4), run=True
    )
    scale_torque_with_density: bool = param_field(
        False, "multiply the torque limit by body_density/998.2"
    )
    max_joint_speed: float = param_field(
        12.0, "commanded joint speed limit, rad/s", (1e-3, 1000.0), run=True
    )
    position_gain: float = param_field(
        30.0, "servo P gain, 1/s: commanded speed = gain x angle error", (1e-3, 1e4)
    )
    target_limit_deg: float = param_field(
        30.0, "joint targets are clipped to +-this, deg (paper 30)", (1e-3, 90.0), run=True
    )
    batch_size: int = param_field(1, "fish in one world, evaluated side by side", (1, 10000))
    runaway_speed: float = param_field(
        50.0,
        "a body faster than this (m/s), or a non-finite state, marks its fish "
        "diverged: worst fitness, flagged, the others go on",
        (1e-3, 1e9),
    )
    robot_description: str = param_field(
        "",
        "the body as URDF text, as robot_state_publisher takes it: a chain of box links and "
        "revolute joints (fluid_sim_node/body.py); '' = the built-in fish of joints equal boxes "
        "of body_length x body_width x body_thickness",
        run=True,
        file_flag="body",
    )
    engine: str = param_field(
        "pybullet",
        "physics engine: pybullet (default) or mujoco (the same model, "
        "several times faster; agrees to ~1 %)",
        choices=ENGINES,
        run=True,
    )

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ConfigError naming the first value that is wrong: each field against what it
        declares (type, range, choices: `check_fields`), then the rules between fields."""
        check_fields(self)
        if self.body_density is not None and self.body_density <= 0:
            raise ConfigError(
                f"body_density must be a positive finite number (unset: the fluid's), got "
                f"{self.body_density!r}"
            )
        if self.drag_model in MUJOCO_FLUID_MODELS and self.engine != "mujoco":
            raise ConfigError(
                f"drag_model {self.drag_model} is MuJoCo's own fluid model: it needs engine "
                f"mujoco, not {self.engine}"
            )
        if self.added_mass and self.engine != "mujoco":
            raise ConfigError(
                f"added_mass needs engine mujoco (its mass matrix takes the fluid's), not "
                f"{self.engine}"
            )
        if self.added_mass and self.drag_model == "mujoco-ellipsoid":
            raise ConfigError(
                "added_mass with drag_model mujoco-ellipsoid would count the fluid twice: the "
                "ellipsoid model has added-mass terms of its own (set added_mass to 0)"
            )
        if self.skin_friction and self.drag_model != "pressure":
            raise ConfigError(
                f"skin_friction is a term of the pressure model; drag_model {self.drag_model} "
                "has none (set it to 0)"
            )
        if self.robot_description:
            self._check_body()
        bodies = self.batch_size * (self.joints + 1)
        if bodies > MAX_BODIES:
            raise ConfigError(
                f"a world of {self.batch_size} fish x {self.joints + 1} boxes = {bodies} bodies "
                "is more "
                f"than one simulator takes ({MAX_BODIES}: building it would take minutes and "
                "GBs); "
                "lower batch_size or split the population over workers (workers:=/w0,/w1,...)"
            )
        if self.position_gain * self.engine_step > 1.0:
            raise ConfigError(
                "position_gain x time_step / substeps must be <= 1 (else the servo overshoots "
                "every "
                f"engine step), got {self.position_gain!r} x {self.engine_step!r}"
            )

    def _check_body(self) -> None:
        """The rules between a URDF body and the rest: one line naming what is wrong."""
        try:
            body = self.body
            body.check_engine_chain()
        except BodyError as exc:
            raise ConfigError(f"robot_description: {exc}") from None
        if len(body.joints) != self.joints:
            raise ConfigError(
                f"robot_description: its body has {len(body.joints)} joints; joints is "
                f"{self.joints} (set it to {len(body.joints)})"
            )
        if self.added_mass and not body.uniform:
            raise ConfigError(
                "added_mass takes equal boxes (one strip-theory plate for all); the body of "
                "robot_description has boxes of different sizes"
            )

    @property
    def body(self) -> Body:
        """The fish the engines build: robot_description's chain, or the built-in fish as its
        own URDF (`body.fish_urdf`), read through the same parser: one way in."""
        return parse_cached(self.description, self.target_limit_deg)

    @property
    def description(self) -> str:
        """The body's URDF text, as the simulator publishes it on /robot_description:
        robot_description, or the built-in fish's (`body.fish_urdf`)."""
        return self.robot_description or fish_urdf(self)

    @property
    def start_x(self) -> float:
        """The head box's centre at the start, m, x: the whole fish's centre of mass at the
        origin (paper eq. 11's start). The built-in fish's equal boxes: body_length / 2 - box / 2,
        as it always was (bit for bit); a URDF body's from its boxes' masses."""
        if not self.robot_description:
            return self.body_length / 2 - self.box_size[0] / 2
        body = self.body
        lengths = [size[0] for size in body.sizes]
        masses = body.masses(1.0)
        offset, behind = [], 0.0  # each centre's distance behind the head's centre
        for k, length in enumerate(lengths):
            offset.append(behind)
            if k + 1 < len(lengths):
                behind += length / 2 + lengths[k + 1] / 2
        return sum(m * d for m, d in zip(masses, offset)) / sum(masses)

    @property
    def engine_step(self) -> float:
        """The engine's time step in s: the control step over the substeps."""
        return self.time_step / self.substeps

    @property
    def compiled(self) -> bool:
        """Whether its world runs whole control steps compiled, without the GIL: the MuJoCo
        world with the pressure law (skin friction or not), without added mass."""
        return self.engine == "mujoco" and self.drag_model == "pressure" and not self.added_mass

    @property
    def rho_body(self) -> float:
        """Body density in kg/m^3 (the fluid's when not set)."""
        return self.fluid_density if self.body_density is None else self.body_density

    @property
    def torque_limit(self) -> float:
        """The joint torque limit in N m actually applied."""
        if self.scale_torque_with_density:
            return self.max_torque * self.rho_body / WATER_DENSITY
        return self.max_torque

    @property
    def box_size(self) -> tuple[float, float, float]:
        """Full extents (x, y, z) of one box in m."""
        return (self.body_length / (self.joints + 1), self.body_width, self.body_thickness)

    @classmethod
    def from_params(cls, values: dict) -> "SimConfig":
        """Build from ROS parameter values (0 for an optional field means unset); validated."""
        values = dict(values)
        for f in fields(cls):
            if f.default is None and values.get(f.name) == 0.0:
                values[f.name] = None
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in known})

    def with_body(self, urdf: str) -> "SimConfig":
        """A copy whose fish is the URDF `urdf` (robot_description), its joints counted from it;
        ConfigError in one line for a body the engines cannot take."""
        try:
            joints = len(parse_cached(urdf, self.target_limit_deg).joints)
        except BodyError as exc:
            raise ConfigError(f"robot_description: {exc}") from None
        return replace(self, robot_description=urdf, joints=joints)

    def with_(self, **changes) -> "SimConfig":
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """The fields as a plain dict (for metadata and ROS parameters)."""
        return asdict(self)


@dataclass(frozen=True)
class SimNodeConfig(SimConfig):
    """The `fluid_sim` node's parameters: the simulator's plus how the node runs episodes."""

    steps: int = param_field(
        300,
        "control steps per episode (paper 300; what a goal asking for 0 gets)",
        (1, 10**7),
        run=True,
    )
    step_timeout: float = param_field(
        5.0, "s to wait for the controller's command of a step before aborting", (1e-3, 3600.0)
    )
    stream_every: int = param_field(
        1, "publish poses, fluid forces and markers every k-th step (when watched)", (1, 10**6)
    )
    run_owner: str = param_field(
        "",
        "the node whose run owns this simulator ('' = none; an evolution node sets itself): "
        "while it is in the graph, a parameter set from anyone else is refused",
    )
    marker_lane_spacing: float = param_field(
        0.0,
        "m between fish lanes in the markers (0: the markers sit on "
        "fish_poses; > 0 draws the fish apart for the eye, off their poses)",
        (0.0, 100.0),
    )

    def sim_config(self) -> SimConfig:
        """The physics part."""
        return SimConfig(**{f.name: getattr(self, f.name) for f in fields(SimConfig)})


#: The simulator's settings an evolution run owns (declared with run=True above): the run takes
#: them as its own parameters and flags, sets them on every simulator, records them and checks
#: them on resume. A new one needs only its declaration here and the code that uses it.
RUN_FIELDS = run_fields(SimConfig)
#: ... and with the episode's length, what a run sets on every `fluid_sim` node.
RUN_NODE_FIELDS = run_fields(SimNodeConfig)
