"""Fluid Fish simulator core: fluid forces, the flat fish, a batched PyBullet world."""
from .config import DRAG_MODELS, PHYSICS_VERSION, PAPER_DENSITIES, ConfigError, ParamSpec, SimConfig, SimNodeConfig, param_specs
from .world import FishWorld, PhysicsError

__all__ = ["SimConfig", "SimNodeConfig", "ConfigError", "ParamSpec", "param_specs", "FishWorld", "PhysicsError",
           "PAPER_DENSITIES", "DRAG_MODELS", "PHYSICS_VERSION"]
