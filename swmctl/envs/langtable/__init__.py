"""LangTable: a pybullet re-implementation of Language-Table (8 blocks, a peg, 10 Hz, 180x320 RGB)."""

from swmctl.envs.langtable.blocks import BLOCK_SETS
from swmctl.envs.langtable.env import LangTableEnv
from swmctl.envs.langtable.tasks import Task, parse_task

import gymnasium as _gym

if "swmctl/LangTable-v0" not in _gym.registry:
    _gym.register("swmctl/LangTable-v0", entry_point="swmctl.envs.langtable.env:LangTableEnv",
                  max_episode_steps=None)

__all__ = ["BLOCK_SETS", "LangTableEnv", "Task", "parse_task"]
