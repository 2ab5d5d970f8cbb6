"""A world-model planning agent behind the proposer interface, to drive a collection's trunk.

``swmctl collect --policy planner --policy-run SWM_RUN --task T`` runs the MPPI agent of
``swmctl eval`` (no base policy) as the trunk policy, so that the states the planner itself visits,
where a model's wrong answers hold it (docs/world-model.md: a reach that hovers beside the cube),
become branch points of the next model's data: DAgger for a world model.

The collector calls ``reset()``, ``observe(frame, info)`` after every step and ``propose(1,
generator)`` for a new chunk; this class plans it from the latest frame with the task's spec. The
plan draws its samples from the collector's generator, so the trunk is a function of the seed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from swmctl.errors import SwmctlError

DEFAULT_PLANNER = "mppi"


class PlannerProposer:
    """Plans ``horizon``-action chunks for ``task`` with the world model at ``model_path``."""

    def __init__(self, model_path: str | Path, world: str, task: str, horizon: int = 16, execute: int = 4,
                 planner: str = DEFAULT_PLANNER) -> None:
        from swmctl.model.checkpoint import resolve_checkpoint
        from swmctl.model.swm import SemanticWorldModel
        from swmctl.planning.agent import PlanningAgent
        from swmctl.planning.base import get_planner

        model = SemanticWorldModel.load(resolve_checkpoint(Path(model_path))).freeze()
        if model.world != world:
            raise SwmctlError(f"{model_path} is a {model.world} world model, the collection is in {world}")
        self.world, self.task = world, task
        self.agent = PlanningAgent(model, None, get_planner(planner), horizon=horizon, execute=execute)
        self.frame: np.ndarray | None = None  # the latest frame; None until an episode's reset frame

    def reset(self) -> None:
        self.frame = None

    def observe(self, frame: np.ndarray, info: dict[str, Any]) -> None:
        if self.frame is None:  # the reset frame: the spec of a task may depend on the reset (LangTable separate)
            from swmctl.planning.spec import load_task_spec

            self.agent.reset(load_task_spec(self.world, self.task, info))
        self.frame = frame

    def propose(self, n: int, generator: torch.Generator) -> np.ndarray:
        """(1, horizon, A): the agent's plan for the latest frame (its later replans warm-start from it)."""
        if n != 1:
            raise SwmctlError("a planner trunk proposes one chunk at a time: it cannot be sampled for branches")
        if self.frame is None:
            raise SwmctlError("the planner trunk has no frame yet: observe the reset frame first")
        self.agent.generator = generator
        self.agent.act(self.frame)
        assert self.agent.previous is not None  # act() keeps the whole plan
        return np.asarray(self.agent.previous, np.float32)[None]
