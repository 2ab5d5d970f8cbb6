"""The in-memory form of one trajectory, shared by every world."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Episode:
    """One trajectory of T actions.

    ``rgb`` and every array in ``states`` hold T + 1 entries: the observation before each action
    and the one after the last action (so a question about the state after ``a[i:i+h]`` reads
    entry ``i + h``). ``attrs`` holds JSON-serialisable metadata (env, seed, policy, task,
    success, object names, ...).
    """

    seed: int
    rgb: np.ndarray  # (T+1, H, W, 3) uint8
    actions: np.ndarray  # (T, A) float32
    states: dict[str, np.ndarray]  # each (T+1, ...)
    attrs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = len(self.actions)
        if self.rgb.dtype != np.uint8 or self.rgb.ndim != 4 or self.rgb.shape[-1] != 3:
            raise ValueError(f"rgb must be uint8 (T+1, H, W, 3), got {self.rgb.dtype} {self.rgb.shape}")
        if len(self.rgb) != t + 1:
            raise ValueError(f"rgb has {len(self.rgb)} frames for {t} actions (need T + 1)")
        for k, v in self.states.items():
            if len(v) != t + 1:
                raise ValueError(f"state {k!r} has {len(v)} entries for {t} actions (need T + 1)")

    @property
    def num_steps(self) -> int:
        return int(len(self.actions))
