"""LangTable tasks, chosen by name, with the paper's success tests.

Grammar (block names are ``colour_shape``, e.g. ``red_moon``):

- ``reach_<block>``: the peg centre within 0.05 m of the block.
- ``separate_<block>`` or ``separate_<block>_from_<b1>[_and_<b2>...]``: every "avoid" block
  farther than 0.1 m from the centre block. Without ``_from_`` the reset places two avoid blocks
  (chosen by the seed) touching the centre block; the chosen ones are in ``info['task']``.
- ``push_<a>_to_<b>``: block-to-block centre distance below 0.075 m (the paper's threshold).
- ``push_<a>_to_<b>_then_<c>_to_<d>...``: pushes achieved in order (multi-step).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from swmctl.envs.langtable.blocks import ALL_BLOCKS, BLOCK_SETS, COLORS, SHAPES
from swmctl.errors import SwmctlError

REACH_DIST = 0.05
SEPARATE_DIST = 0.10
PUSH_DIST = 0.075
DEFAULT_AVOID = 2

_BLOCK = rf"(?:{'|'.join(COLORS)})_(?:{'|'.join(SHAPES)})"


@dataclass(frozen=True)
class Subgoal:
    """One step of a task. ``kind`` is reach | separate | push."""

    kind: str
    block: str  # reach target, separate centre, push source
    other: str | None = None  # push destination
    avoid: tuple[str, ...] = ()  # separate: the blocks to keep away


@dataclass(frozen=True)
class Task:
    name: str
    subgoals: tuple[Subgoal, ...]
    random_avoid: bool = False  # separate_<block>: avoid blocks are drawn at reset

    @property
    def blocks(self) -> set[str]:
        out: set[str] = set()
        for g in self.subgoals:
            out |= {g.block, *g.avoid, *([g.other] if g.other else [])}
        return out

    def with_avoid(self, avoid: tuple[str, ...]) -> "Task":
        g = self.subgoals[0]
        return Task(self.name, (Subgoal("separate", g.block, avoid=avoid),), random_avoid=False)

    def to_dict(self) -> dict:
        return {"name": self.name, "subgoals": [
            {"kind": g.kind, "block": g.block, "other": g.other, "avoid": list(g.avoid)} for g in self.subgoals]}


def parse_task(name: str) -> Task:
    """Parse a task name; raise :class:`SwmctlError` with the grammar on a bad one."""
    if not isinstance(name, str) or not name:
        raise SwmctlError("empty task name")
    m = re.fullmatch(rf"reach_({_BLOCK})", name)
    if m:
        return Task(name, (Subgoal("reach", m.group(1)),))
    m = re.fullmatch(rf"separate_({_BLOCK})(?:_from_({_BLOCK}(?:_and_{_BLOCK})*))?", name)
    if m:
        centre = m.group(1)
        if m.group(2) is None:
            return Task(name, (Subgoal("separate", centre),), random_avoid=True)
        avoid = tuple(re.findall(_BLOCK, m.group(2)))
        if centre in avoid or len(set(avoid)) != len(avoid):
            raise SwmctlError(f"task {name!r}: avoid blocks must be distinct and differ from {centre}")
        return Task(name, (Subgoal("separate", centre, avoid=avoid),))
    m = re.fullmatch(rf"push_({_BLOCK}_to_{_BLOCK}(?:_then_{_BLOCK}_to_{_BLOCK})*)", name)
    if m:
        goals = []
        for part in m.group(1).split("_then_"):
            a, b = part.split("_to_")
            if a == b:
                raise SwmctlError(f"task {name!r}: cannot push {a} to itself")
            goals.append(Subgoal("push", a, other=b))
        return Task(name, tuple(goals))
    raise SwmctlError(
        f"unknown task {name!r}: use reach_<block>, separate_<block>[_from_<block>[_and_<block>]], "
        f"push_<block>_to_<block>[_then_<block>_to_<block>]; blocks are colour_shape, e.g. red_moon")


def block_set_for(task: Task | None, ood: bool) -> str:
    """The block set an episode uses; checks that the task's blocks are in it."""
    set_name = "ood" if ood else "train"
    if task is None:
        return set_name
    unknown = sorted(b for b in task.blocks if b not in ALL_BLOCKS)
    if unknown:
        raise SwmctlError(f"task {task.name!r} names blocks that exist in no block set: {', '.join(unknown)}")
    missing = sorted(b for b in task.blocks if b not in BLOCK_SETS[set_name])
    if missing:
        other = "train" if ood else "ood"
        hint = f" (they are in the {other} set: {'drop' if ood else 'pass'} --ood)" if all(
            b in BLOCK_SETS[other] for b in task.blocks) else ""
        raise SwmctlError(f"task {task.name!r}: {', '.join(missing)} not in the {set_name} block set{hint}")
    return set_name


def subgoal_gap(g: Subgoal, names: tuple[str, ...], peg_xy: np.ndarray, block_xy: np.ndarray) -> float:
    """The paper's success test of one subgoal as a signed distance (metres): negative when it
    passes; else how far the tested distance still has to shrink (reach, push) or grow (separate,
    the closest avoid block)."""
    idx = {n: i for i, n in enumerate(names)}
    a = block_xy[idx[g.block]]
    if g.kind == "reach":
        return float(np.linalg.norm(peg_xy - a)) - REACH_DIST
    if g.kind == "separate":
        return SEPARATE_DIST - min((float(np.linalg.norm(block_xy[idx[o]] - a)) for o in g.avoid), default=np.inf)
    if g.kind == "push":
        return float(np.linalg.norm(block_xy[idx[g.other]] - a)) - PUSH_DIST
    raise ValueError(g.kind)


def subgoal_done(g: Subgoal, names: tuple[str, ...], peg_xy: np.ndarray, block_xy: np.ndarray) -> bool:
    """The paper's success test of one subgoal on a state (strict: at the threshold it fails)."""
    return subgoal_gap(g, names, peg_xy, block_xy) < 0


def subgoal_to_go(g: Subgoal, names: tuple[str, ...], peg_xy: np.ndarray, block_xy: np.ndarray) -> float:
    """How far (metres) a state is from passing :func:`subgoal_done`: 0 when it passes (or sits at
    the threshold itself), else the gap. A failed episode's final value tells a near miss from a
    wrong push."""
    return max(subgoal_gap(g, names, peg_xy, block_xy), 0.0)


@dataclass
class TaskProgress:
    """Tracks multi-step tasks: subgoals must be achieved in order."""

    task: Task
    index: int = 0
    done_at: list[int] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.index >= len(self.task.subgoals)

    def update(self, step: int, names: tuple[str, ...], peg_xy: np.ndarray, block_xy: np.ndarray) -> bool:
        while not self.success and subgoal_done(self.task.subgoals[self.index], names, peg_xy, block_xy):
            self.index += 1
            self.done_at.append(step)
        return self.success

    def to_go(self, names: tuple[str, ...], peg_xy: np.ndarray, block_xy: np.ndarray) -> float:
        """:func:`subgoal_to_go` of the current subgoal (0 once the task is done)."""
        return 0.0 if self.success else subgoal_to_go(self.task.subgoals[self.index], names, peg_xy, block_xy)
