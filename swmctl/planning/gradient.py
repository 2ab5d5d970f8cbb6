"""Gradient planning: ascend V w.r.t. the actions of a proposal, the world model frozen.

Steps are taken in normalised action units with Adam (``lr`` per step and dimension), after
clipping the gradient norm; actions are clamped to the bounds after every step. Several
proposals are refined together in one batch. The plan returned is the best sequence scored
(the proposal included), so the value never drops below the proposal's.
Cost: ``iterations + 1`` batched forward+backward passes.

Defaults are the paper's LangTable settings (10 iterations, lr 0.02, clip 1); OGBench used
20 iterations, lr 0.2, clip 10 (``defaults_for("ogbench")``).
"""

from __future__ import annotations

import torch

from swmctl.errors import SwmctlError
from swmctl.planning.base import Planner, register
from swmctl.planning.value import ValueFunction

WORLD_DEFAULTS = {"langtable": {"iterations": 10, "lr": 0.02, "clip": 1.0},
                  "ogbench": {"iterations": 20, "lr": 0.2, "clip": 10.0}}


def defaults_for(world: str) -> dict[str, float]:
    return dict(WORLD_DEFAULTS.get(world, WORLD_DEFAULTS["langtable"]))


@register("gradient")
class GradientPlanner(Planner):
    def __init__(self, iterations: int = 10, lr: float = 0.02, clip: float = 1.0) -> None:
        if iterations < 1 or lr <= 0 or clip <= 0:
            raise SwmctlError(f"gradient planning needs iterations >= 1, lr > 0, clip > 0; got {iterations}, {lr}, {clip}")
        self.iterations, self.lr, self.clip = int(iterations), float(lr), float(clip)

    def _plan(self, value: ValueFunction, proposals: torch.Tensor | None,
              generator: torch.Generator) -> tuple[torch.Tensor, list[float], float]:
        stats = value.model.action_stats
        if proposals is None:  # no base policy: start from standing still
            proposals = stats.unnormalize(torch.zeros(1, value.horizon, value.action_dim))
        u = stats.normalize(proposals).clone().requires_grad_(True)
        opt = torch.optim.Adam([u], lr=self.lr)
        best_u, best_v = u.detach()[0].clone(), -float("inf")
        history: list[float] = []
        for it in range(self.iterations + 1):
            v = value(stats.unnormalize(u))
            vd = v.detach()
            i = int(vd.argmax())
            if float(vd[i]) > best_v:
                best_v, best_u = float(vd[i]), u.detach()[i].clone()
            if it == self.iterations:
                break  # the last pass only scores the final step
            history.append(best_v)
            opt.zero_grad()
            (-v.sum()).backward()
            torch.nn.utils.clip_grad_norm_([u], self.clip)
            opt.step()
            with torch.no_grad():
                u.clamp_(-1, 1)
        history.append(best_v)
        return stats.unnormalize(best_u), history, best_v
