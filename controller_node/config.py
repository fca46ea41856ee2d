"""Parameters of the `ann_controller` node (mirrored 1:1 to its ROS parameters)."""

from __future__ import annotations

from dataclasses import dataclass, fields

from fluidfish.params import ConfigError, check_fields, param_field

__all__ = ["ControllerConfig"]


@dataclass(frozen=True)
class ControllerConfig:
    """What the controller needs besides its genomes (which come through set_genomes)."""

    joints: int = param_field(2, "hinge actuators n of the fish the genomes drive", (1, 20))
    target_limit_deg: float = param_field(
        30.0, "output scale: targets in +-this, deg (paper 30)", (1e-3, 90.0)
    )
    run_owner: str = param_field(
        "",
        "the node whose run owns this controller ('' = none; an evolution node sets itself): "
        "while it is in the graph, a parameter set from anyone else is refused",
    )

    def __post_init__(self) -> None:
        check_fields(self)
        if (
            isinstance(self.joints, bool)
            or not isinstance(self.joints, int)
            or not 1 <= self.joints <= 20
        ):
            raise ConfigError(f"joints must be an integer in [1, 20], got {self.joints!r}")
        if (
            not isinstance(self.target_limit_deg, (int, float))
            or not 0 < self.target_limit_deg <= 90
        ):
            raise ConfigError(
                f"target_limit_deg must be in (0, 90], got {self.target_limit_deg!r}"
            )

    @classmethod
    def from_params(cls, values: dict) -> "ControllerConfig":
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in known})
