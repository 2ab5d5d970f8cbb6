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
    branches: "BranchSet | None" = None  # counterfactual chunks rolled out from trunk states

    def __post_init__(self) -> None:
        t = len(self.actions)
        if self.rgb.dtype != np.uint8 or self.rgb.ndim != 4 or self.rgb.shape[-1] != 3:
            raise ValueError(f"rgb must be uint8 (T+1, H, W, 3), got {self.rgb.dtype} {self.rgb.shape}")
        if len(self.rgb) != t + 1:
            raise ValueError(f"rgb has {len(self.rgb)} frames for {t} actions (need T + 1)")
        for k, v in self.states.items():
            if len(v) != t + 1:
                raise ValueError(f"state {k!r} has {len(v)} entries for {t} actions (need T + 1)")
        if self.branches is not None and len(self.branches) and int(self.branches.start.max()) > t:
            raise ValueError(f"a branch starts at step {int(self.branches.start.max())} of a {t}-step episode")

    @property
    def num_steps(self) -> int:
        return int(len(self.actions))


@dataclass
class BranchSet:
    """B alternative action chunks, each rolled out (physics only) from a state of the trunk.

    Branch ``b`` starts from trunk state ``S_i`` with ``i = start[b]`` (its image is the trunk
    frame ``rgb[i]``), executes ``actions[b]`` (H actions) and reaches ``states[k][b, t]`` after
    ``t`` of them; entry 0 is the trunk state itself. ``kind[b]`` indexes ``kinds`` (how the chunk
    was made: the oracle's continuation, with noise, rotated, another subgoal's oracle, random...).
    Branches of one start share the trunk image and differ only in their actions: the data that
    teaches a world model to compare action chunks from one state.
    """

    start: np.ndarray  # (B,) int32
    kind: np.ndarray  # (B,) int8
    actions: np.ndarray  # (B, H, A) float32
    states: dict[str, np.ndarray]  # each (B, H + 1, ...)
    kinds: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        b = len(self.start)
        if self.actions.ndim != 3 or len(self.actions) != b or len(self.kind) != b:
            raise ValueError(f"branch arrays disagree: start {self.start.shape}, kind {self.kind.shape}, "
                             f"actions {self.actions.shape} (need (B,), (B,), (B, H, A))")
        h = self.actions.shape[1]
        for k, v in self.states.items():
            if v.shape[:2] != (b, h + 1):
                raise ValueError(f"branch state {k!r} has shape {v.shape}, need ({b}, {h + 1}, ...)")
        if b and (int(self.kind.max()) >= len(self.kinds) or int(self.kind.min()) < 0):
            raise ValueError("branch kind index outside the kinds list")

    def __len__(self) -> int:
        return int(len(self.start))

    @property
    def horizon(self) -> int:
        return int(self.actions.shape[1])

    @staticmethod
    def stack(starts: list[int], kinds_idx: list[int], actions: list[np.ndarray],
              states: list[dict[str, np.ndarray]], kinds: tuple[str, ...],
              state_dtype: Any = np.float32) -> "BranchSet":
        """A BranchSet from per-branch lists (actions (H, A), states {key: (H + 1, ...)}).

        States are cast to ``state_dtype``; ``None`` keeps each key's own dtype (worlds whose
        trunk schema mixes bool contact facts with float64 replay state).
        """
        if not starts:
            raise ValueError("no branches to stack")
        return BranchSet(start=np.asarray(starts, np.int32), kind=np.asarray(kinds_idx, np.int8),
                         actions=np.stack(actions).astype(np.float32),
                         states={k: np.stack([s[k] for s in states]).astype(
                                     states[0][k].dtype if state_dtype is None else state_dtype)
                                 for k in states[0]},
                         kinds=tuple(kinds))
