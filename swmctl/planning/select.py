"""Best-of-N: score the base policy's proposals with V and return the best one, unchanged.

No refinement, so the plan is always one of the base policy's own chunks: the planner cannot leave
the action distribution the base learned. Gradient ascent can, and where the world model
overrates chunks no base would propose it trades the base's successes for them (OGBench stacking,
docs/base-policy.md). Cost: one batched forward pass over the proposals.
"""

from __future__ import annotations

import torch

from swmctl.errors import SwmctlError
from swmctl.planning.base import Planner, register
from swmctl.planning.value import ValueFunction


@register("select")
class SelectPlanner(Planner):
    def _plan(self, value: ValueFunction, proposals: torch.Tensor | None,
              generator: torch.Generator) -> tuple[torch.Tensor, list[float], float]:
        if proposals is None or len(proposals) < 2:
            raise SwmctlError("the select planner picks the best of a base policy's samples: "
                              "give --policy RUN_DIR and --proposals N (N >= 2)")
        with torch.no_grad():
            v = value(proposals)
        i = int(v.argmax())
        return proposals[i], [float(v[i])], float(v[i])
