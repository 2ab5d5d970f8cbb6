"""LangTable: a pybullet re-implementation of Language-Table (8 blocks, a peg, 10 Hz, 180x320 RGB)."""

from swmctl.envs.langtable.blocks import BLOCK_SETS
from swmctl.envs.langtable.env import LangTableEnv
from swmctl.envs.langtable.tasks import Task, parse_task

__all__ = ["BLOCK_SETS", "LangTableEnv", "Task", "parse_task"]
