"""Fluid Fish simulator core: fluid forces, the flat fish, a batched world in PyBullet or MuJoCo.

Importing it loads nothing heavy (names are imported on first use) and no engine ever:
`open_world` imports the engine of the world it opens. Imported after gymnasium, it registers
the Gymnasium environment `fluidfish/Swim-v0` (`gym_env`; `gym.make("fluid_sim_node:
fluidfish/Swim-v0")` imports it so); a process without gymnasium never loads it."""

import sys

from fluidfish.lazy import lazy_exports

_WHERE = {
    **dict.fromkeys(
        (
            "DRAG_MODELS",
            "ENGINES",
            "PAPER_DENSITIES",
            "PHYSICS_VERSION",
            "ConfigError",
            "SimConfig",
            "SimNodeConfig",
        ),
        ".config",
    ),
    "SwimTask": ".task",
    "TaskError": ".task",
    "open_world": ".engines",
    "BatchWorld": ".world",
}
__all__ = list(_WHERE)
__getattr__, __dir__ = lazy_exports(__name__, _WHERE)

if "gymnasium" in sys.modules:  # a Gymnasium user: the environment is registered with the package
    from . import gym_env  # noqa: F401
