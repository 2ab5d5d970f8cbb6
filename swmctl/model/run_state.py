"""A world-model run's resumable state: the loader of ``trainer_state.pt`` and the clock of
checkpoints by time.

``trainer_state.pt`` holds the optimizer state, ``step``, ``best`` (the best balanced test
accuracy so far), ``elapsed`` (training seconds across resumes) and ``saqa`` (the dataset's real
path). It is loaded with ``weights_only=True`` and every field is checked, so a truncated or
foreign file fails in one line.

Checkpoints by time: besides every ``eval_every`` steps and at the end of the budget, ``last/``
and the state are written after ``first_checkpoint_minutes`` (default 0.5) of training and then
every ``checkpoint_minutes`` (default 5), so a kill -9 loses at most that much training.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from swmctl.errors import SwmctlError


def load_run_state(path: Path) -> dict[str, Any]:
    import torch

    hint = f"; remove {path.parent} (or use another --out) to start afresh"
    try:
        st = torch.load(path, weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch's unpickler raises many kinds (KeyError, EOFError, ...) for bad bytes
        msg = (str(e).strip().splitlines() or [""])[0][:160]
        raise SwmctlError(f"cannot read the run state {path} ({type(e).__name__}: {msg}){hint}") from None
    if not isinstance(st, dict):
        raise SwmctlError(f"{path} is not a swmctl run state (got {type(st).__name__}){hint}")
    checks = {"optimizer": (dict, "a mapping"), "step": (int, "an integer"), "best": ((int, float), "a number"),
              "elapsed": ((int, float), "a number")}
    for k, (tp, desc) in checks.items():
        v = st.get(k)
        if k not in st or not isinstance(v, tp) or isinstance(v, bool):
            raise SwmctlError(f"{path}: field {k!r} must be {desc}, got {type(v).__name__}{hint}")
    if st["step"] < 0 or not math.isfinite(st["elapsed"]) or st["elapsed"] < 0 or not math.isfinite(st["best"]):
        raise SwmctlError(f"{path}: step / elapsed must be >= 0 and best finite, got {st['step']}, "
                          f"{st['elapsed']}, {st['best']}{hint}")
    return st


def restore_optimizer(opt: Any, st: dict[str, Any], path: Path) -> None:
    try:
        opt.load_state_dict(st["optimizer"])
    except (ValueError, KeyError, TypeError, RuntimeError) as e:
        raise SwmctlError(f"{path}: field 'optimizer' does not fit this model ({str(e)[:160]}); "
                          "use another --out") from None


class CheckpointClock:
    """Says when a checkpoint by time is due: ``first_s`` after the start of this process's
    training, then every ``every_s`` (both in training seconds, ``elapsed0`` = resumed time)."""

    def __init__(self, elapsed0: float, first_s: float, every_s: float):
        self.every_s = every_s
        self.next_s = elapsed0 + min(first_s, every_s)

    def due(self, elapsed: float) -> bool:
        if elapsed < self.next_s:
            return False
        while self.next_s <= elapsed:
            self.next_s += self.every_s
        return True
