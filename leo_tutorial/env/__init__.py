"""The block world: task specs, the pybullet scene and gripper, the heightmap camera and the
Gymnasium environment, registered on import as ``leo_tutorial/BS-v0`` ... ``leo_tutorial/HB4-v0``.

    >>> import gymnasium as gym, leo_tutorial
    >>> env = gym.make("leo_tutorial/HB1-v0", heightmap_size=64, in_hand_size=12)
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym

from leo_tutorial.env.block_env import BlockConstructionEnv
from leo_tutorial.env.camera import HeightmapCamera, rotated_crop
from leo_tutorial.env.tasks import BLOCK, TASKS, TaskSpec, get_task

TASK_NAMES = tuple(TASKS)


def env_id(task: str) -> str:
    """Gymnasium id of a task: ``env_id("HB4") == "leo_tutorial/HB4-v0"``."""
    return f"leo_tutorial/{get_task(task).name}-v0"


def make_env(task: str, **kwargs: Any) -> BlockConstructionEnv:
    """A :class:`BlockConstructionEnv` without Gymnasium's wrappers (what the library uses)."""
    return BlockConstructionEnv(task=task, **kwargs)


for _name, _spec in TASKS.items():
    if f"leo_tutorial/{_name}-v0" not in gym.registry:
        gym.register(id=f"leo_tutorial/{_name}-v0", entry_point=BlockConstructionEnv,
                     kwargs={"task": _name}, max_episode_steps=None, disable_env_checker=False)

__all__ = ["BlockConstructionEnv", "HeightmapCamera", "rotated_crop", "TASKS", "TASK_NAMES", "TaskSpec",
           "BLOCK", "get_task", "env_id", "make_env"]
