"""MPPI: sample around a mean, weight by softmax(V / temperature) over the elites, refit mean and std.

Works in normalised action units ([-1, 1] per dimension, the model's action statistics), so one set
of settings serves both worlds. The first iteration samples uniformly in the bounds, or starts from
the given proposals (base-policy samples, or the previous plan shifted by the executed actions):
they are its first candidates, all of them even when there are more than ``samples``, and the
rest of the batch is noise around the first proposal; every later iteration includes the current
mean as one candidate. The plan returned is the best sequence scored (the final mean is scored
too), so more iterations never lower the value. Cost: ``iterations + 1`` batched forward passes
of ``samples`` candidates each (the first of max(samples, proposals)).
"""

from __future__ import annotations

import torch

from swmctl.errors import SwmctlError
from swmctl.planning.base import Planner, register
from swmctl.planning.value import ValueFunction


@register("mppi")
class MPPIPlanner(Planner):
    def __init__(self, iterations: int = 8, samples: int = 16, elites: int = 4, temperature: float = 0.1,
                 init_std: float = 1.0, std_min: float = 0.05, std_max: float = 1.0) -> None:
        if iterations < 1 or samples < 2 or not 1 <= elites <= samples:
            raise SwmctlError(f"mppi needs iterations >= 1, samples >= 2, 1 <= elites <= samples; "
                              f"got {iterations}, {samples}, {elites}")
        if temperature <= 0 or not 0 < std_min <= std_max:
            raise SwmctlError("mppi needs temperature > 0 and 0 < std_min <= std_max")
        self.iterations, self.samples, self.elites = int(iterations), int(samples), int(elites)
        self.temperature, self.init_std = float(temperature), float(init_std)
        self.std_min, self.std_max = float(std_min), float(std_max)

    def _plan(self, value: ValueFunction, proposals: torch.Tensor | None,
              generator: torch.Generator) -> tuple[torch.Tensor, list[float], float]:
        stats = value.model.action_stats
        shape = (value.horizon, value.action_dim)
        k = self.samples
        if proposals is None:
            u = torch.rand((k, *shape), generator=generator) * 2 - 1  # uniform in the bounds
        else:
            p = stats.normalize(proposals)  # every proposal is scored, none dropped
            extra = k - len(p)
            if extra > 0:
                noise = torch.randn((extra, *shape), generator=generator) * self.init_std
                u = torch.cat([p, (p[:1] + noise).clamp(-1, 1)])
            else:
                u = p
        best_u, best_v = u[0], -float("inf")
        history: list[float] = []
        mean = std = None
        for it in range(self.iterations):
            if it > 0:
                noise = torch.randn((k - 1, *shape), generator=generator) * std
                u = torch.cat([mean[None], (mean + noise).clamp(-1, 1)])
            with torch.no_grad():
                v = value(stats.unnormalize(u))
            i = int(v.argmax())
            if float(v[i]) > best_v:
                best_v, best_u = float(v[i]), u[i].clone()
            history.append(best_v)
            top = v.topk(self.elites).indices
            w = torch.softmax((v[top] - v[top].max()) / self.temperature, dim=0)
            elite = u[top]
            mean = (w[:, None, None] * elite).sum(0)
            var = (w[:, None, None] * (elite - mean) ** 2).sum(0)
            std = var.sqrt().clamp(self.std_min, self.std_max)
        with torch.no_grad():
            v_mean = float(value(stats.unnormalize(mean)[None])[0])
        if v_mean >= best_v:
            best_v, best_u = v_mean, mean
        return stats.unnormalize(best_u), history, best_v
