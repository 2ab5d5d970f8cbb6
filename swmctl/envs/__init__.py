"""Simulated worlds. Each world is imported lazily so LangTable never imports MuJoCo."""

from __future__ import annotations

import importlib

from swmctl.envs.base import CollectConfig, EpisodeTimings, World
from swmctl.errors import SwmctlError

WORLD_MODULES: dict[str, str] = {
    "langtable": "swmctl.envs.langtable.world",
    "ogbench": "swmctl.envs.ogbench_cube.world",
}


def get_world(name: str) -> World:
    """Return the world registered as ``name``."""
    mod = WORLD_MODULES.get(name)
    if mod is None:
        raise SwmctlError(f"unknown env {name!r}: choose one of {', '.join(sorted(WORLD_MODULES))}")
    try:
        module = importlib.import_module(mod)
    except ModuleNotFoundError as e:
        raise SwmctlError(f"env {name!r} is not available: {e}") from None
    return module.WORLD


__all__ = ["CollectConfig", "EpisodeTimings", "World", "WORLD_MODULES", "get_world"]
