"""Parameters of the simulator core (and, mirrored 1:1, of the `fluid_sim` ROS node)."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

__all__ = ["SimConfig", "ConfigError", "PAPER_DENSITIES", "DRAG_MODELS", "WATER_DENSITY"]

#: The paper's six fluids (Table 3), kg/m^3: air ... water.
PAPER_DENSITIES = (1.2, 200.0, 400.0, 600.0, 800.0, 998.2)
WATER_DENSITY = 998.2
DRAG_MODELS = ("paper", "faces")


class ConfigError(ValueError):
    """A parameter value the simulator cannot work with; the message names it."""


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

    fluid_density: float = WATER_DENSITY      # kg/m^3
    body_density: float | None = None         # kg/m^3; None = equal to the fluid (neutral)
    drag_coefficient: float = 1.5             # C_D of a box (paper)
    drag_model: str = "paper"                 # "paper": per body at the COM; "faces": per face patch
    face_patches: int = 2                     # faces model: patches per face edge (k x k per face)
    gravity: float = 9.807                    # m/s^2 (paper)
    time_step: float = 1.0 / 60.0             # s (paper)
    joints: int = 2                           # hinge actuators n (paper: 2; variants 3 and 5)
    body_length: float = 0.30                 # m, total length of the fish
    body_width: float = 0.10                  # m
    body_thickness: float = 0.01              # m
    max_torque: float = 0.01                  # N m, per joint: binds in water, not in air
    scale_torque_with_density: bool = False   # torque limit x body_density/998.2 (invariance tests)
    max_joint_speed: float = 12.0             # rad/s, commanded joint speed limit
    position_gain: float = 30.0               # 1/s, P gain: commanded speed = gain x angle error
    target_limit_deg: float = 30.0            # deg, joint targets are clipped to +-this (paper)
    batch_size: int = 1                       # fish in one world, evaluated side by side

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ConfigError naming the first value that is out of range."""
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be a positive finite number, got {value!r}")

        for name in ("fluid_density", "drag_coefficient", "time_step", "body_length",
                     "body_width", "body_thickness", "max_joint_speed", "position_gain",
                     "target_limit_deg"):
            positive(name)
        if self.body_density is not None:
            positive("body_density")
        for name in ("gravity", "max_torque"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.drag_model not in DRAG_MODELS:
            raise ConfigError(f"drag_model must be one of {', '.join(DRAG_MODELS)}, got {self.drag_model!r}")
        for name, low, high in (("joints", 1, 20), ("batch_size", 1, 10000), ("face_patches", 1, 8)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ConfigError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
        if self.target_limit_deg > 90:
            raise ConfigError(f"target_limit_deg must be <= 90, got {self.target_limit_deg!r}")
        if self.time_step > 0.1:
            raise ConfigError(f"time_step must be <= 0.1 s, got {self.time_step!r}")
        if self.position_gain * self.time_step > 1.0:
            raise ConfigError(
                f"position_gain x time_step must be <= 1 (else the servo overshoots every step), "
                f"got {self.position_gain!r} x {self.time_step!r}")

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

    def with_(self, **changes) -> "SimConfig":
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """The fields as a plain dict (for metadata and ROS parameters)."""
        return asdict(self)

    @classmethod
    def field_names(cls) -> list[str]:
        """Names of all fields, in declaration order."""
        return [f.name for f in fields(cls)]
