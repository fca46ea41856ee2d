"""Fluid Fish simulator core: fluid forces, the flat fish, a batched PyBullet world."""
from .config import DRAG_MODELS, PAPER_DENSITIES, PHYSICS_VERSION, ConfigError, SimConfig, SimNodeConfig
from .task import SwimTask, TaskError
from .world import FishWorld

__all__ = ["SimConfig", "SimNodeConfig", "ConfigError", "FishWorld", "SwimTask", "TaskError",
           "PAPER_DENSITIES", "DRAG_MODELS", "PHYSICS_VERSION"]
