"""Fluid Fish simulator core: fluid forces, the flat fish, a batched PyBullet world."""
from .config import DRAG_MODELS, PAPER_DENSITIES, ConfigError, SimConfig
from .world import FishWorld, PhysicsError

__all__ = ["SimConfig", "ConfigError", "FishWorld", "PhysicsError", "PAPER_DENSITIES", "DRAG_MODELS"]
