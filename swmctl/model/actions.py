"""Per-dimension action normalisation to [-1, 1], with statistics saved in the checkpoint."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from swmctl.errors import SwmctlError
from swmctl.utils.io import write_json_atomic

FILE = "action_stats.json"


@dataclass(frozen=True)
class ActionStats:
    low: tuple[float, ...]
    high: tuple[float, ...]

    @property
    def dim(self) -> int:
        return len(self.low)

    @classmethod
    def from_bounds(cls, low: float | list[float], high: float | list[float], dim: int | None = None) -> "ActionStats":
        lo = np.broadcast_to(np.asarray(low, np.float64), (dim,) if dim else np.shape(low))
        hi = np.broadcast_to(np.asarray(high, np.float64), lo.shape)
        if np.any(hi <= lo):
            raise SwmctlError(f"action bounds need high > low, got {lo} / {hi}")
        return cls(tuple(map(float, lo)), tuple(map(float, hi)))

    def normalize(self, actions: torch.Tensor) -> torch.Tensor:
        lo = torch.as_tensor(self.low, dtype=actions.dtype, device=actions.device)
        hi = torch.as_tensor(self.high, dtype=actions.dtype, device=actions.device)
        return (actions - lo) / (hi - lo) * 2 - 1

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        lo = torch.as_tensor(self.low, dtype=x.dtype, device=x.device)
        hi = torch.as_tensor(self.high, dtype=x.dtype, device=x.device)
        return (x + 1) / 2 * (hi - lo) + lo

    def save(self, folder: str | os.PathLike) -> None:
        write_json_atomic(Path(folder) / FILE, {"low": list(self.low), "high": list(self.high)})

    @classmethod
    def load(cls, folder: str | os.PathLike) -> "ActionStats":
        p = Path(folder) / FILE
        try:
            d = json.loads(p.read_text())
            return cls(tuple(map(float, d["low"])), tuple(map(float, d["high"])))
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
            raise SwmctlError(f"cannot read action statistics {p}: {e}") from None
