"""The closed-loop planning agent: plan ``horizon`` actions, execute the first ``execute``, replan.

Subgoals are pursued in order; before each plan the world model's zero-horizon answers on the
current frame decide whether the current subgoal is complete (``Subgoal.is_done``), and, for a
subgoal with an undo threshold, whether the one before it has come undone (``Subgoal.is_undone``:
the cube was dropped), which sends the agent back to it. A proposer
(a base policy) gives the starting sequences; without one, MPPI warm-starts from the previous plan
shifted by the executed actions and the gradient planner starts from that shifted plan too.
``SubgoalProposers`` holds one proposer per subgoal (a multi-step task's push policies): the one of
the current subgoal proposes, switched with the subgoal, also when the proposals are executed
without planning (``planner=None`` with a world model, which still judges the subgoals).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence

import numpy as np
import torch

from swmctl.planning.base import Planner, PlanResult
from swmctl.planning.spec import TaskSpec, check_objective
from swmctl.planning.value import Scorer, ValueFunction


class Proposer(Protocol):
    """A base policy: sees every step (``observe``), proposes ``n`` sequences of ``horizon`` raw actions.

    A proposer may have ``frames_needed``: how many of the latest frames a proposal reads. The
    evaluation runner then renders only those before each decision and passes None for the
    other steps' frames; a proposer without it is given every frame.
    """

    def reset(self) -> None: ...

    def observe(self, frame: np.ndarray | None, info: dict[str, Any]) -> None: ...

    def propose(self, n: int, generator: torch.Generator) -> np.ndarray: ...


class SubgoalProposers:
    """One proposer per subgoal; ``select(i)`` picks the one that proposes. Every one of them sees
    every frame, so the next subgoal's policy has its observation history when it takes over."""

    def __init__(self, proposers: Sequence[Proposer]) -> None:
        if not proposers:
            raise ValueError("SubgoalProposers needs at least one proposer")
        self.proposers, self.index = list(proposers), 0

    def reset(self) -> None:
        self.index = 0
        for p in self.proposers:
            p.reset()

    def observe(self, frame: np.ndarray | None, info: dict[str, Any]) -> None:
        for p in self.proposers:
            p.observe(frame, info)

    @property
    def frames_needed(self) -> int | None:
        """The most frames any of them reads (None if one of them needs every frame)."""
        needs = [getattr(p, "frames_needed", None) for p in self.proposers]
        return None if any(n is None for n in needs) else max(needs)

    def select(self, subgoal_index: int) -> None:
        self.index = min(int(subgoal_index), len(self.proposers) - 1)

    def propose(self, n: int, generator: torch.Generator) -> np.ndarray:
        return self.proposers[self.index].propose(n, generator)


@dataclass
class AgentStats:
    plans: int = 0
    plan_seconds: float = 0.0
    model_calls: int = 0
    value_gain: list[float] = field(default_factory=list)  # V(plan) - V(proposal) where a proposal exists
    subgoal_switches: list[int] = field(default_factory=list)  # step at which each subgoal was judged done
    switched_from: list[int] = field(default_factory=list)  # the subgoal each of those switches left
    subgoal_reverts: list[int] = field(default_factory=list)  # steps at which the agent went back a subgoal
    # every act() call chooses one chunk; its whole time (image encoding, completion test, proposals,
    # plan) is what a chunk costs, where plan_seconds counts the planner alone
    decisions: int = 0
    act_seconds: float = 0.0


@dataclass(frozen=True)
class Decision:
    """What one ``act`` call decided, handed to the agent's ``on_decision`` hook (tracing, logging)."""

    step: int  # env steps taken before this decision
    subgoal_before: int  # the agent's subgoal before its completion test
    subgoal: int  # the subgoal it planned for
    features: Any  # the frame's ``encode_image`` features (None when no world model read the frame)
    actions: np.ndarray  # the chosen chunk, (horizon, A) raw actions


def zero_horizon_p_yes(model: Scorer, questions: Sequence[str], features: Any) -> np.ndarray:
    """p(yes) of each question about the current frame (no actions), from its ``encode_image``
    features: what the completion test of a subgoal reads."""
    no_actions = torch.zeros(1, 0, len(model.action_stats.low))
    with torch.no_grad():
        return model.score(None, no_actions, questions, [0], image_features=features)[0, 0].cpu().numpy()


class PlanningAgent:
    """Acts in an env by planning with a world model (``planner=None``: the proposer acts alone).

    ``spec`` may be given later, per episode, with ``reset(spec)``. ``on_decision``, if set, is
    called with a ``Decision`` at the end of every ``act``: a public hook for tracing the agent
    (benchmarks/subgoal_trace.py) without reaching into its internals.
    """

    on_decision: Callable[[Decision], None] | None = None

    def __init__(self, model: Scorer, spec: TaskSpec | None, planner: Planner | None, horizon: int = 16,
                 subchunk: int = 8, execute: int = 4, proposer: Proposer | None = None,
                 proposals: int = 1, seed: int = 0, objective: str | None = None) -> None:
        if planner is None and proposer is None:
            raise ValueError("an agent needs a planner, a proposer, or both")
        if not 1 <= execute <= horizon:
            raise ValueError(f"execute must be in [1, {horizon}], got {execute}")
        self.model, self.spec, self.planner, self.proposer = model, spec, planner, proposer
        self.horizon, self.subchunk, self.execute, self.proposals = horizon, subchunk, execute, proposals
        self.seed = seed
        self.objective = check_objective(objective)
        self.reset()

    def reset(self, spec: TaskSpec | None = None, seed: int | None = None) -> None:
        if spec is not None:
            self.spec = spec
        if seed is not None:
            self.seed = seed
        self.generator = torch.Generator().manual_seed(self.seed)
        self.subgoal_index = 0
        self.steps = 0
        self.previous: np.ndarray | None = None
        self.last: PlanResult | None = None
        self.stats = AgentStats()
        if self.proposer is not None:
            self.proposer.reset()

    def _update_subgoal(self, features: torch.Tensor) -> None:
        """Go back while the subgoal before the current one has come undone, then forward while the
        current one is done. An undo threshold is below its completion threshold, so the same
        answers never send the agent back and forth within one decision."""
        goals = self.spec.subgoals
        while self.subgoal_index > 0 and goals[self.subgoal_index - 1].undo_threshold is not None:
            before = goals[self.subgoal_index - 1]
            if not before.is_undone(zero_horizon_p_yes(self.model, before.questions, features)):
                break
            self.subgoal_index -= 1
            self.stats.subgoal_reverts.append(self.steps)
        while self.subgoal_index < len(goals) - 1:
            goal = goals[self.subgoal_index]
            if not goal.is_done(zero_horizon_p_yes(self.model, goal.questions, features)):
                break
            self.stats.switched_from.append(self.subgoal_index)
            self.subgoal_index += 1
            self.stats.subgoal_switches.append(self.steps)

    def _shifted_previous(self) -> np.ndarray | None:
        if self.previous is None:
            return None
        rest = self.previous[self.execute:]
        pad = np.zeros((self.execute, rest.shape[1]), np.float32)  # zero = stand still
        return np.concatenate([rest, pad])[None]

    def observe(self, frame: np.ndarray | None, info: dict[str, Any] | None = None) -> None:
        """Every step the env takes (the reset frame included), for the proposer's history;
        ``frame`` is None for a step that was not rendered (see ``frames_needed``)."""
        if self.proposer is not None:
            self.proposer.observe(frame, info or {})

    @property
    def frames_needed(self) -> int | None:
        """How many of the latest frames the next decision reads: the frame it acts on (the planner
        and the completion test read that one only), or the proposer's history; None: every frame."""
        if self.proposer is None:
            return 1
        need = getattr(self.proposer, "frames_needed", None)
        return None if need is None else max(1, int(need))

    def act(self, frame: np.ndarray) -> np.ndarray:
        """The next ``execute`` raw actions for the current ``frame`` (already observed), shape (execute, A).

        With a world model the subgoals are judged first (zero-horizon answers), so the proposer of
        the subgoal that is current now proposes; without a planner its first proposal is executed.
        """
        t0 = time.perf_counter()
        features = None
        subgoal_before = self.subgoal_index
        if self.model is not None and (self.planner is not None or len(self.spec.subgoals) > 1):
            with torch.no_grad():
                features = self.model.encode_image(frame)  # once for the completion test and the plan
            if len(self.spec.subgoals) > 1:
                self._update_subgoal(features)
        if isinstance(self.proposer, SubgoalProposers):
            self.proposer.select(self.subgoal_index)
        proposals = None
        if self.proposer is not None:
            proposals = self.proposer.propose(self.proposals, self.generator)
        if self.planner is None:
            plan = np.asarray(proposals, np.float32)[0]
        else:
            if proposals is None:
                proposals = self._shifted_previous()
            value = ValueFunction(self.model, frame, self.spec.subgoals[self.subgoal_index],
                                  self.horizon, self.subchunk, features=features, objective=self.objective)
            result = self.planner.plan(value, proposals, self.generator)
            self.last = result
            self.stats.plans += 1
            self.stats.plan_seconds += result.seconds
            self.stats.model_calls += result.model_calls
            if result.value_before is not None:
                self.stats.value_gain.append(result.value - result.value_before)
            plan = result.actions
        self.previous = plan
        if self.on_decision is not None:
            self.on_decision(Decision(self.steps, subgoal_before, self.subgoal_index, features, plan))
        self.steps += self.execute
        self.stats.decisions += 1
        self.stats.act_seconds += time.perf_counter() - t0
        return plan[: self.execute]
