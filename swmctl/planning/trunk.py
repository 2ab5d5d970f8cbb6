"""A world-model planning agent behind the proposer interface, to drive a collection's trunk.

``swmctl collect --policy planner --policy-run SWM_RUN --task T`` runs the agent of ``swmctl
eval`` as the trunk policy, so that the states the planner itself visits, where a model's wrong
answers hold it (docs/world-model.md: a reach that hovers beside the cube), become branch points
of the next model's data: DAgger for a world model. Without a base policy the agent is MPPI;
with ``--planner-base BASE_RUN`` it is the eval's agent over that base (LangTable: gradient
ascent from the best of 8 samples; OGBench: the best of 16), and the base's samples at the
branch points become the ``policy`` branches (:attr:`PlannerProposer.base`).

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
    """Plans ``horizon``-action chunks for ``task`` with the world model at ``model_path``, from
    the samples of the base policy at ``base_run`` when one is given."""

    def __init__(self, model_path: str | Path, world: str, task: str, horizon: int = 16, execute: int = 4,
                 planner: str = DEFAULT_PLANNER, base_run: str | Path | None = None) -> None:
        from swmctl.model.checkpoint import resolve_checkpoint
        from swmctl.model.swm import SemanticWorldModel
        from swmctl.planning.agent import PlanningAgent
        from swmctl.planning.base import get_planner

        model = SemanticWorldModel.load(resolve_checkpoint(Path(model_path))).freeze()
        if model.world != world:
            raise SwmctlError(f"{model_path} is a {model.world} world model, the collection is in {world}")
        self.world, self.task = world, task
        self.base: Any | None = None  # the base policy's proposer: its samples are the 'policy' branches
        proposals, objective = 1, None
        if base_run is not None:
            from swmctl.planning.commands import AUTO_PLANNER, default_planning, task_objective
            from swmctl.policies.proposer import load_proposer

            self.base = load_proposer(Path(base_run), world, horizon)
            planner, proposals = default_planning(AUTO_PLANNER, None, 1, world)  # type: ignore[assignment]
            objective = task_objective(world, task, planner, 1)
        self.planner = planner
        self.agent = PlanningAgent(model, None, get_planner(planner), horizon=horizon, execute=execute,
                                   proposer=self.base, proposals=proposals, objective=objective)
        self.frame: np.ndarray | None = None  # the latest frame; None until an episode's reset frame

    def reset(self) -> None:
        self.frame = None

    def observe(self, frame: np.ndarray, info: dict[str, Any]) -> None:
        if self.frame is None:  # the reset frame: the spec of a task may depend on the reset (LangTable separate)
            from swmctl.planning.spec import load_task_spec

            self.agent.reset(load_task_spec(self.world, self.task, info))  # also resets the base's history
        self.agent.observe(frame, info)  # the base policy's frame history
        self.frame = frame

    def propose(self, n: int, generator: torch.Generator) -> np.ndarray:
        """(1, horizon, A): the agent's plan for the latest frame (its later replans warm-start from it)."""
        if n != 1:
            raise SwmctlError("a planner trunk proposes one chunk at a time: its branches sample the base "
                              "policy (PlannerProposer.base)")
        if self.frame is None:
            raise SwmctlError("the planner trunk has no frame yet: observe the reset frame first")
        self.agent.generator = generator
        self.agent.act(self.frame)
        assert self.agent.previous is not None  # act() keeps the whole plan
        return np.asarray(self.agent.previous, np.float32)[None]
