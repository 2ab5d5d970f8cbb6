"""Per-dimension min-max normalisation to [-1, 1], fitted on the training data and saved with
the checkpoint (``normalization.json``), so a policy maps its outputs back to env units itself."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from swmctl.errors import SwmctlError
from swmctl.utils.io import write_json_atomic

FILE = "normalization.json"
# A dimension whose range in the data is below this is treated as constant: it maps to 0 and back
# to its value, instead of dividing by ~0 (e.g. a gripper command that never changes).
MIN_RANGE = 1e-6


@dataclass(frozen=True)
class MinMaxNormalizer:
    """``x -> 2 (x - low) / (high - low) - 1`` per dimension; ``low`` maps to -1, ``high`` to +1."""

    low: tuple[float, ...]
    high: tuple[float, ...]

    @property
    def dim(self) -> int:
        return len(self.low)

    @classmethod
    def fit(cls, data: np.ndarray) -> "MinMaxNormalizer":
        """Fit on ``data`` (N, D)."""
        x = np.asarray(data, np.float64)
        if x.ndim != 2 or len(x) == 0:
            raise SwmctlError(f"cannot fit a normaliser on data of shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise SwmctlError("training data holds NaN or infinite values")
        return cls(tuple(map(float, x.min(0))), tuple(map(float, x.max(0))))

    def _scale_offset(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.asarray(self.low, np.float64), np.asarray(self.high, np.float64)
        span = hi - lo
        const = span < MIN_RANGE
        scale = np.where(const, 1.0, 2.0 / np.where(const, 1.0, span))
        # constant dims: centre the value on 0 (scale 1); others: low -> -1
        offset = np.where(const, -(lo + hi) / 2, -1.0 - lo * scale)
        return scale, offset

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        scale, offset = self._scale_offset()
        return x * torch.as_tensor(scale, dtype=x.dtype, device=x.device) + torch.as_tensor(offset, dtype=x.dtype,
                                                                                            device=x.device)

    def unnormalize(self, y: torch.Tensor) -> torch.Tensor:
        scale, offset = self._scale_offset()
        return (y - torch.as_tensor(offset, dtype=y.dtype, device=y.device)) / torch.as_tensor(
            scale, dtype=y.dtype, device=y.device)

    def to_dict(self) -> dict[str, list[float]]:
        return {"low": list(self.low), "high": list(self.high)}

    @classmethod
    def from_dict(cls, d: dict) -> "MinMaxNormalizer":
        low, high = tuple(map(float, d["low"])), tuple(map(float, d["high"]))
        if len(low) != len(high):
            raise ValueError("low and high differ in length")
        return cls(low, high)


@dataclass(frozen=True)
class PolicyNormalization:
    """The action normaliser and, when the policy reads low-dim state, the state normaliser."""

    action: MinMaxNormalizer
    state: MinMaxNormalizer | None = None

    def save(self, folder: str | os.PathLike) -> None:
        d = {"action": self.action.to_dict()}
        if self.state is not None:
            d["state"] = self.state.to_dict()
        write_json_atomic(Path(folder) / FILE, d)

    @classmethod
    def load(cls, folder: str | os.PathLike) -> "PolicyNormalization":
        p = Path(folder) / FILE
        try:
            d = json.loads(p.read_text())
            state = MinMaxNormalizer.from_dict(d["state"]) if "state" in d else None
            return cls(MinMaxNormalizer.from_dict(d["action"]), state)
        except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
            raise SwmctlError(f"cannot read normalisation statistics {p}: {e}") from None
