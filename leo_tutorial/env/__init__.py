"""The block world: task specs, the pybullet scene and gripper, the heightmap camera and the
Gymnasium environment, registered on import as ``leo_tutorial/BS-v0`` ... ``leo_tutorial/HB4-v0``.

    >>> import gymnasium as gym, leo_tutorial
    >>> env = gym.make("leo_tutorial/HB1-v0", heightmap_size=64, in_hand_size=12)

Importing it is cheap: the environment and the camera (which need pybullet) are imported on
first use, and pybullet's start-up banner is kept out of the output (:mod:`leo_tutorial.env._imports`).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import gymnasium as gym

from leo_tutorial.env._imports import lazy_package, quiet_pybullet
from leo_tutorial.env.tasks import BLOCK, TASKS, TaskSpec, get_task

if TYPE_CHECKING:
    from leo_tutorial.env.block_env import BlockConstructionEnv

quiet_pybullet()  # before any module of this package imports pybullet
lazy_package(__name__, {"block_env": ("BlockConstructionEnv",), "camera": ("HeightmapCamera", "rotated_crop")})

TASK_NAMES = tuple(TASKS)
ENTRY_POINT = "leo_tutorial.env.block_env:BlockConstructionEnv"  #: what Gymnasium imports on gym.make


def env_id(task: str) -> str:
    """Gymnasium id of a task: ``env_id("HB4") == "leo_tutorial/HB4-v0"``."""
    return f"leo_tutorial/{get_task(task).name}-v0"


def make_env(task: str, **kwargs: Any) -> BlockConstructionEnv:
    """A :class:`BlockConstructionEnv` without Gymnasium's wrappers (what the library uses)."""
    from leo_tutorial.env.block_env import BlockConstructionEnv

    return BlockConstructionEnv(task=task, **kwargs)


for _name, _spec in TASKS.items():
    if f"leo_tutorial/{_name}-v0" not in gym.registry:
        gym.register(id=f"leo_tutorial/{_name}-v0", entry_point=ENTRY_POINT,
                     kwargs={"task": _name}, max_episode_steps=None, disable_env_checker=False)

__all__ = ["BlockConstructionEnv", "HeightmapCamera", "rotated_crop", "TASKS", "TASK_NAMES", "TaskSpec",
           "BLOCK", "get_task", "env_id", "make_env"]
