"""Fluid Fish simulator core: fluid forces, the flat fish, a batched world in PyBullet or MuJoCo."""
from .config import DRAG_MODELS, ENGINES, PAPER_DENSITIES, PHYSICS_VERSION, ConfigError, SimConfig, SimNodeConfig
from .task import SwimTask, TaskError
from .world import BatchWorld, FishWorld, open_world

__all__ = ["SimConfig", "SimNodeConfig", "ConfigError", "FishWorld", "BatchWorld", "open_world", "SwimTask", "TaskError",
           "PAPER_DENSITIES", "DRAG_MODELS", "ENGINES", "PHYSICS_VERSION"]
