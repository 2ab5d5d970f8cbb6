"""The planning value V^{T,c}: weighted desired-answer probabilities summed over action prefixes.

For a subgoal with questions Q_q, desired answers A*_q and weights W_q, and a candidate action
sequence a_{1:T}, the paper's value (``objective="prob"``)::

    V(a) = sum_{j in {c, 2c, ..., T}} sum_q W_q * p(A*_q | S, a_{1:j}, Q_q)

and its log form (``objective="logprob"``, the default), the same sum over W_q * log p(...).
Summing over prefixes of c actions rewards reaching the goal early. Why the log: when no
candidate can make a desired answer likely yet (the peg 25 cm from the block it must touch,
p ~ 1e-4 for all of them), the probabilities are flat at zero and MPPI drifts at random, while
the log keeps the model's ranking (1e-4 beats 1e-6): measured in docs/planning.md. The image is encoded once
when the value is built; every call scores all candidates x prefixes x questions in ONE batched
forward pass of the world model (``calls`` counts them), so a plan of I iterations costs I
forward passes (plus one image encoding).
"""

from __future__ import annotations

from typing import Protocol, Sequence

import numpy as np
import torch

from swmctl.errors import SwmctlError
from swmctl.planning.spec import DEFAULT_OBJECTIVE, Subgoal, check_objective


class Scorer(Protocol):
    """What the value needs from a world model (SemanticWorldModel satisfies it)."""

    action_stats: object

    def encode_image(self, image: np.ndarray) -> torch.Tensor: ...

    def score(self, image: np.ndarray | None, candidates: torch.Tensor, questions: Sequence[str],
              prefix_lengths: Sequence[int] | None = None,
              image_features: torch.Tensor | None = None) -> torch.Tensor: ...

    # Optional: ``score_logodds`` (same arguments; log p(yes) - log p(no)) gives exact log-values;
    # a scorer without it gets log(clamped p).


_P_FLOOR = 1e-12  # log-value of a scorer that only gives probabilities: p clamped here


def objective_for(subgoal: Subgoal, objective: str | None) -> str:
    """The objective a plan for ``subgoal`` maximises: ``objective`` if given (a command-line
    choice for every subgoal), else the subgoal's spec, else DEFAULT_OBJECTIVE."""
    return check_objective(objective) or subgoal.objective or DEFAULT_OBJECTIVE


def prefix_lengths(horizon: int, subchunk: int) -> list[int]:
    """c, 2c, ..., and always the full horizon: the prefixes the value sums over."""
    if horizon < 1 or subchunk < 1:
        raise SwmctlError(f"horizon and sub-chunk must be >= 1, got {horizon} and {subchunk}")
    out = list(range(subchunk, horizon + 1, subchunk))
    if not out or out[-1] != horizon:
        out.append(horizon)
    return out


def desired_log_probs(model: Scorer, image: np.ndarray | None, actions: torch.Tensor, questions: Sequence[str],
                      prefixes: Sequence[int], desired: torch.Tensor,
                      features: torch.Tensor | None = None) -> torch.Tensor:
    """log p(desired answer) of every question after every prefix: (N, P, Q), one model call.

    Exact through ``score_logodds`` where the model has it; log(clamped p) otherwise."""
    logodds = getattr(model, "score_logodds", None)
    if logodds is None:
        p = model.score(image, actions, questions, prefixes, image_features=features)
        q = p.double().clamp(_P_FLOOR, 1 - _P_FLOOR)  # float64: 1 - 1e-12 rounds to 1 in float32
        z = (torch.log(q) - torch.log1p(-q)).to(p.dtype)
    else:
        z = logodds(image, actions, questions, prefixes, image_features=features)
    return terms_from_logodds(z, desired, "logprob")


def terms_from_logodds(z: torch.Tensor, desired: torch.Tensor, objective: str) -> torch.Tensor:
    """The value's terms from log p(yes) - log p(not yes) (questions on the last axis, ``desired``
    one bool per question): log p(desired) for "logprob", p(desired) for "prob"."""
    z = torch.where(desired.to(z.device), z, -z)  # log-odds of the desired answer
    return torch.nn.functional.logsigmoid(z) if objective == "logprob" else torch.sigmoid(z)


def desired_terms(model: Scorer, image: np.ndarray | None, actions: torch.Tensor, questions: Sequence[str],
                  prefixes: Sequence[int], desired: torch.Tensor, objective: str,
                  features: torch.Tensor | None = None) -> torch.Tensor:
    """The value's terms, (N, P, Q) from one model call: log p(desired) for "logprob", p(desired)
    for "prob"."""
    if objective == "logprob":
        return desired_log_probs(model, image, actions, questions, prefixes, desired, features)
    p = model.score(image, actions, questions, prefixes, image_features=features)
    return torch.where(desired.to(p.device), p, 1.0 - p)


class SubgoalValue:
    """What every planning value shares: a subgoal's desired answers and weights, the objective,
    the model's action bounds, the check of a candidate batch's shape, clamping, and a count of
    model calls. ``prefixes`` are the action counts whose answers the value sums (the full chunk
    unless a subclass says more)."""

    def __init__(self, model: Scorer, subgoal: Subgoal, horizon: int, objective: str | None = None) -> None:
        """``objective`` is "logprob" (sum of W log p), "prob" (the paper's sum of W p) or None (the
        subgoal's own, see ``objective_for``)."""
        self.model, self.subgoal, self.horizon = model, subgoal, int(horizon)
        self.objective = objective_for(subgoal, objective)
        self.prefixes = [self.horizon]
        stats = model.action_stats
        self.low = torch.tensor(stats.low, dtype=torch.float32)
        self.high = torch.tensor(stats.high, dtype=torch.float32)
        self.action_dim = len(stats.low)
        self._desired = torch.from_numpy(subgoal.desired)
        self._weights = torch.from_numpy(subgoal.weights)
        self.calls = 0

    @property
    def max_value(self) -> float:
        """V when every desired answer has probability 1 (the value's scale)."""
        return 0.0 if self.objective == "logprob" else float(self._weights.sum()) * len(self.prefixes)

    def _terms(self, image: np.ndarray | None, actions: torch.Tensor, objective: str,
               features: torch.Tensor | None = None) -> torch.Tensor:
        """``desired_terms`` of this subgoal on the planner's device, counted as one model call."""
        self.calls += 1
        return desired_terms(self.model, image, actions, self.subgoal.questions, self.prefixes, self._desired,
                             objective, features).to(self._weights.device)

    def check_candidates(self, actions: torch.Tensor) -> None:
        if actions.ndim != 3 or actions.shape[1:] != (self.horizon, self.action_dim):
            raise SwmctlError(f"candidates must have shape (N, {self.horizon}, {self.action_dim}), "
                              f"got {tuple(actions.shape)}")

    def clamp(self, actions: torch.Tensor) -> torch.Tensor:
        """Actions clipped to the model's action bounds (the env's)."""
        return torch.max(torch.min(actions, self.high), self.low)


class ValueFunction(SubgoalValue):
    """V^{T,c} of one subgoal at one image; differentiable w.r.t. the candidate actions."""

    def __init__(self, model: Scorer, image: np.ndarray, subgoal: Subgoal, horizon: int = 16,
                 subchunk: int = 8, features: torch.Tensor | None = None,
                 objective: str | None = None) -> None:
        """``features`` from ``model.encode_image(image)`` skip encoding the image again;
        ``objective`` as in ``SubgoalValue``."""
        super().__init__(model, subgoal, horizon, objective)
        self.image = image  # the current frame, for planners that predict frames from it (avd)
        self.subchunk = int(subchunk)
        self.prefixes = prefix_lengths(self.horizon, self.subchunk)
        if features is None:
            with torch.no_grad():
                features = model.encode_image(image)  # once per plan
        self.features = features

    def desired_probs(self, actions: torch.Tensor) -> torch.Tensor:
        """p(desired answer) for (N, T, A) raw actions: (N, P, Q), one batched model call
        (on the planner's device: a GPU model's answers come back)."""
        self.check_candidates(actions)
        return self._terms(None, actions, "prob", self.features)

    def desired_log_probs(self, actions: torch.Tensor) -> torch.Tensor:
        """log p(desired answer) for (N, T, A) raw actions: (N, P, Q), one batched model call."""
        self.check_candidates(actions)
        return self._terms(None, actions, "logprob", self.features)

    def __call__(self, actions: torch.Tensor) -> torch.Tensor:
        """V of each of the (N, T, A) raw candidates: (N,)."""
        self.check_candidates(actions)
        return (self._terms(None, actions, self.objective, self.features) * self._weights).sum(dim=(1, 2))
