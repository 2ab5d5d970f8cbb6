"""Environments for closed-loop evaluation, one constructor for both worlds."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from swmctl.errors import SwmctlError

def make_eval_env(world: str, task: str, ood: bool = False, max_steps: int | None = None) -> gym.Env:
    """A gymnasium env of ``world`` running ``task`` that terminates on success; ``max_steps``
    None keeps the world's own episode length (LangTable 120, OGBench 200)."""
    length = {} if max_steps is None else {"max_steps": int(max_steps)}
    if world == "langtable":
        from swmctl.envs.langtable.env import LangTableEnv

        return LangTableEnv(task=task, ood=ood, terminate_on_success=True, **length)
    if world == "ogbench":
        from swmctl.envs.ogbench_cube.gl import ensure_gl

        ensure_gl()  # MUJOCO_GL must be chosen before mujoco is imported
        from swmctl.envs.ogbench_cube.gym_env import CubeWorldEnv

        return CubeWorldEnv(task=task, ood=ood, terminate_on_success=True, **length)
    raise SwmctlError(f"unknown world {world!r}: choose langtable or ogbench")


def check_task(world: str, task: str, ood: bool) -> None:
    """Fail early (one line) on a task name the world cannot run."""
    if world == "langtable":
        from swmctl.envs.langtable.tasks import block_set_for, parse_task

        block_set_for(parse_task(task), ood)
    elif world == "ogbench":
        from swmctl.envs.ogbench_cube.tasks import parse_task as parse_cube_task

        parse_cube_task(task)
    else:
        raise SwmctlError(f"unknown world {world!r}: choose langtable or ogbench")


def success_of(info: dict[str, Any]) -> bool:
    return bool(info.get("success", False))
