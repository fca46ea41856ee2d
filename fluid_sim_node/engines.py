"""Opening a world on the engine a config names. An engine is imported only when a world of it
is opened: `import fluid_sim_node` loads neither PyBullet nor MuJoCo, and a MuJoCo run never
loads PyBullet (nor the reverse)."""

from __future__ import annotations

from .config import SimConfig
from .world import BatchWorld

__all__ = ["open_world"]


def open_world(config: SimConfig) -> BatchWorld:
    """The world of `config` on its engine (`config.engine`): `pybullet_world.PyBulletWorld` or
    `mujoco_world.MujocoWorld`."""
    if config.engine == "mujoco":
        from .mujoco_world import MujocoWorld

        return MujocoWorld(config)
    from .pybullet_world import PyBulletWorld

    return PyBulletWorld(config)
