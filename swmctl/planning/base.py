"""The planner interface: one ``plan`` call turns a value function (and optional proposals) into
an action sequence. A new planner is a small file: subclass ``Planner`` and register it."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import torch

from swmctl.errors import SwmctlError
from swmctl.planning.value import ValueFunction


@dataclass
class PlanResult:
    actions: np.ndarray  # (T, A) raw actions, inside the bounds
    value: float  # V of ``actions``
    value_before: float | None  # V of the first proposal (None without one)
    model_calls: int  # batched world-model forward passes this plan cost
    seconds: float
    history: list[float] = field(default_factory=list)  # best V after each iteration


class Planner(ABC):
    """Plans ``value.horizon`` actions. ``proposals`` (K, T, A) are optional starting sequences
    (a base policy's samples, or the previous plan shifted for a warm start)."""

    name: str = ""

    @abstractmethod
    def _plan(self, value: ValueFunction, proposals: torch.Tensor | None,
              generator: torch.Generator) -> tuple[torch.Tensor, list[float], float]:
        """The planned (T, A) raw actions, the best value after each iteration, and V of the plan."""

    def plan(self, value: ValueFunction, proposals: np.ndarray | None = None,
             generator: torch.Generator | None = None) -> PlanResult:
        t0 = time.perf_counter()
        calls0 = value.calls
        gen = generator if generator is not None else torch.Generator().manual_seed(0)
        props = None
        before = None
        if proposals is not None:
            props = torch.as_tensor(np.asarray(proposals, np.float32))
            if props.ndim == 2:
                props = props[None]
            if props.ndim != 3 or props.shape[1:] != (value.horizon, value.action_dim):
                raise SwmctlError(f"proposals must have shape (K, {value.horizon}, {value.action_dim}) "
                                  f"or ({value.horizon}, {value.action_dim}), got {tuple(props.shape)}")
            if not torch.isfinite(props).all():
                raise SwmctlError("proposals contain NaN or infinite values")
            props = value.clamp(props)
            with torch.no_grad():
                before = float(value(props[:1])[0])
        actions, history, final = self._plan(value, props, gen)
        actions = value.clamp(actions.detach())
        return PlanResult(actions.numpy().astype(np.float32), final, before, value.calls - calls0,
                          time.perf_counter() - t0, history)


_PLANNERS: dict[str, Callable[..., Planner]] = {}


def register(name: str) -> Callable[[type[Planner]], type[Planner]]:
    def deco(cls: type[Planner]) -> type[Planner]:
        cls.name = name
        _PLANNERS[name] = cls
        return cls
    return deco


def planner_names() -> list[str]:
    _load_builtin()
    return sorted(_PLANNERS)


def get_planner(name: str, **settings: Any) -> Planner:
    """A planner by name with keyword settings (unknown names or settings raise one line)."""
    _load_builtin()
    if name not in _PLANNERS:
        raise SwmctlError(f"unknown planner {name!r}: choose one of {', '.join(sorted(_PLANNERS))}")
    settings = check_planner_settings(name, _PLANNERS[name], settings)
    try:
        return _PLANNERS[name](**settings)
    except TypeError as e:
        raise SwmctlError(f"planner {name}: {e}") from None


def _load_builtin() -> None:
    from swmctl.planning import avd, gradient, mppi, select  # noqa: F401  (registers them)


def check_planner_settings(name: str, cls: type, settings: dict[str, Any]) -> dict[str, Any]:
    """Settings typed like the planner's defaults (an integer count, a finite number) and > 0."""
    from swmctl.utils.schema import check_against_defaults, init_defaults

    checked = check_against_defaults(settings, init_defaults(cls), f"--set ({name})", noun="planner")
    for k, v in checked.items():
        if isinstance(v, (int, float)) and not isinstance(v, bool) and v <= 0:
            raise SwmctlError(f"--set ({name}): {k} must be > 0, got {v}")
    return checked
