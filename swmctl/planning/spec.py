"""Task specs: what a planner should make true, as (question, desired answer, weight) per subgoal.

A task family is a YAML file in ``templates/tasks/<world>/<family>.yaml`` (override the folder with
$SWMCTL_TASK_SPECS). It declares its slots and a list of subgoals; each subgoal lists questions by
SAQA family (so the wording is the family's canonical planner wording, one the model was trained
on) or as literal ``text`` with ``{slot}`` placeholders, a desired answer, a positive weight, and
which questions form the completion test (``done: true``): the subgoal is complete when the
model's zero-horizon p(desired answer) of each of them exceeds ``done_threshold``. A subgoal may
also say ``undo_threshold``: once the agent has moved past it, it goes back to it when that
score falls below the threshold (a dropped cube: "grasped" was done and is no longer).

A task name (``push_red_moon_to_blue_cube``, ``separate_green_star_from_red_moon_and_blue_cube``,
``stack_blue_yellow``) is parsed by its world's task grammar into families and slot values;
``load_task_spec`` fills the family files with them.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from swmctl.errors import SwmctlError
from swmctl.utils.io import read_yaml_mapping

_FAMILY_KEYS = {"world", "slots", "subgoals"}
_SUBGOAL_KEYS = {"name", "done_threshold", "undo_threshold", "questions", "objective"}
# What the planners maximise (swmctl.planning.value): the sum of W log p(desired) or of W p.
OBJECTIVES = ("logprob", "prob")
DEFAULT_OBJECTIVE = "logprob"
_QUESTION_KEYS = {"family", "text", "slots", "template", "answer", "weight", "done", "each"}
_PLACEHOLDER = re.compile(r"\{(\w+)\}")


def check_done_threshold(threshold: Any, name: str) -> float:
    """``threshold`` if it is a number in (0, 1), else a one-line error naming it (``name``)."""
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float)) or not 0 < threshold < 1:
        raise SwmctlError(f"{name} must be in (0, 1), got {threshold!r}")
    return float(threshold)


def check_undo_threshold(undo: Any, done: float, name: str) -> float:
    """``undo`` if it is a number in (0, ``done``): below the completion threshold, so that a
    subgoal just judged done is never judged undone by the same answers."""
    value = check_done_threshold(undo, name)
    if value >= done:
        raise SwmctlError(f"{name} must be below the completion threshold {done}, got {undo!r}")
    return value


def check_objective(objective: str | None) -> str | None:
    """``objective`` if it is one of OBJECTIVES or None (each subgoal's own), else a one-line error."""
    if objective is not None and objective not in OBJECTIVES:
        raise SwmctlError(f"unknown objective {objective!r}: choose {' or '.join(OBJECTIVES)}")
    return objective


@dataclass(frozen=True)
class Term:
    """One question of a subgoal with the answer the task wants and its weight in the value."""

    question: str
    desired: bool
    weight: float
    done: bool = False  # part of the completion test


@dataclass(frozen=True)
class Subgoal:
    name: str
    terms: tuple[Term, ...]
    done_threshold: float = 0.9
    objective: str | None = None  # the spec's choice for this subgoal; None: DEFAULT_OBJECTIVE
    # once passed, the agent returns to this subgoal when its done score falls below this (None: never)
    undo_threshold: float | None = None

    @property
    def questions(self) -> list[str]:
        return [t.question for t in self.terms]

    @property
    def desired(self) -> np.ndarray:
        return np.array([t.desired for t in self.terms], dtype=bool)

    @property
    def weights(self) -> np.ndarray:
        return np.array([t.weight for t in self.terms], dtype=np.float32)

    def done_score(self, p_yes_now: np.ndarray) -> float:
        """The least zero-horizon p(desired answer) over the done-test terms: the subgoal counts as
        done when it exceeds ``done_threshold`` (``p_yes_now``: one p(yes) per term)."""
        p = np.asarray(p_yes_now, dtype=np.float64)
        p_desired = np.where(self.desired, p, 1.0 - p)
        mask = np.array([t.done for t in self.terms])
        return float(p_desired[mask].min())

    def is_done(self, p_yes_now: np.ndarray) -> bool:
        """Completion test on zero-horizon p(yes) of ``questions`` (one value per term)."""
        return self.done_score(p_yes_now) > self.done_threshold

    def is_undone(self, p_yes_now: np.ndarray) -> bool:
        """Whether a subgoal the agent has moved past no longer holds (never without ``undo_threshold``)."""
        return self.undo_threshold is not None and self.done_score(p_yes_now) < self.undo_threshold


@dataclass(frozen=True)
class TaskSpec:
    task: str
    world: str
    subgoals: tuple[Subgoal, ...]

    def with_done_threshold(self, threshold: float | None) -> "TaskSpec":
        """This spec with every subgoal's completion threshold replaced (None: unchanged)."""
        if threshold is None:
            return self
        goals = tuple(replace(g, done_threshold=float(threshold)) for g in self.subgoals)
        for g in goals:
            if g.undo_threshold is not None:
                check_undo_threshold(g.undo_threshold, g.done_threshold, f"{self.task}: {g.name}: undo_threshold")
        return replace(self, subgoals=goals)

    def with_undo_threshold(self, threshold: float | None) -> "TaskSpec":
        """This spec with every non-final subgoal's undo threshold replaced (None: unchanged; the
        final subgoal ends the task, there is nothing to go back from)."""
        if threshold is None:
            return self
        for g in self.subgoals:  # the final one too: a threshold is valid or not whatever the task
            check_undo_threshold(threshold, g.done_threshold, "--undo-threshold")
        goals = [replace(g, undo_threshold=float(threshold)) for g in self.subgoals[:-1]]
        return replace(self, subgoals=(*goals, self.subgoals[-1]))

    def describe(self) -> str:
        lines = [f"task {self.task} ({self.world}), {len(self.subgoals)} subgoal(s)"]
        for i, g in enumerate(self.subgoals):
            undo = "" if g.undo_threshold is None else f", undone when p < {g.undo_threshold}"
            lines.append(f"  {i + 1}. {g.name} (done when p > {g.done_threshold}{undo})")
            for t in g.terms:
                lines.append(f"     {t.weight:.2f} x p({'yes' if t.desired else 'no'} | {t.question})"
                             + ("  [done test]" if t.done else ""))
        return "\n".join(lines)


def tasks_dir() -> Path:
    """``templates/tasks`` of the swmctl checkout (override with $SWMCTL_TASK_SPECS)."""
    env = os.environ.get("SWMCTL_TASK_SPECS")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "templates" / "tasks"


# -- reading one family file --------------------------------------------------------------------
def _answer(value: Any, where: str) -> bool:
    # YAML 1.1 reads bare yes/no as booleans; accept both spellings
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("yes", "no"):
        return value.strip().lower() == "yes"
    raise SwmctlError(f"{where}: answer must be yes or no, got {value!r}")


def _weight(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise SwmctlError(f"{where}: weight must be a positive number, got {value!r}")
    return float(value)


def _checked_mapping(obj: Any, keys: set[str], where: str) -> Mapping[str, Any]:
    """``obj`` as a mapping using only ``keys`` (one-line errors otherwise)."""
    if not isinstance(obj, dict):
        raise SwmctlError(f"{where}: expected a mapping with {', '.join(sorted(keys))}")
    if extra := set(obj) - keys:
        raise SwmctlError(f"{where}: unknown key(s) {', '.join(sorted(extra))}")
    return obj


def _render_question(q: Mapping[str, Any], values: Mapping[str, Any], world: str, where: str) -> str:
    """The question text of entry ``q`` with the task's slot ``values`` (object ids) filled in."""
    from swmctl.data.saqa.questions import WORLDS, get_family, question_text

    if "family" in q:
        try:
            fam = get_family(str(q["family"]))
        except SwmctlError as e:
            raise SwmctlError(f"{where}: {e}") from None
        if fam.world != world:
            raise SwmctlError(f"{where}: family {fam.name!r} belongs to {fam.world}, not {world}")
        mapping = q.get("slots") or {}
        if not isinstance(mapping, dict):
            raise SwmctlError(f"{where}: slots must map the family's slots to task slots")
        slots = {}
        for fam_slot, task_slot in mapping.items():
            if task_slot not in values:
                raise SwmctlError(f"{where}: unknown slot {task_slot!r} (the task's slots: {', '.join(values)})")
            slots[fam_slot] = values[task_slot]
        try:
            return question_text(fam.name, slots, template=int(q.get("template", 0)))
        except SwmctlError as e:
            raise SwmctlError(f"{where}: {e}") from None
    text = q.get("text")
    if not isinstance(text, str) or not text.strip():
        raise SwmctlError(f"{where}: a question needs a family or a non-empty text")
    for name in _PLACEHOLDER.findall(text):
        if name not in values:
            raise SwmctlError(f"{where}: unknown slot {{{name}}} (the task's slots: {', '.join(values)})")
    return _PLACEHOLDER.sub(lambda m: WORLDS[world].object_text(str(values[m.group(1)])), text)


def build_subgoals(path: Path, values: Mapping[str, Any]) -> tuple[str, tuple[Subgoal, ...]]:
    """Read family file ``path`` and fill it with slot ``values``: (world, subgoals)."""
    data = _checked_mapping(read_yaml_mapping(path, "task spec"), _FAMILY_KEYS, str(path))
    world = data.get("world")
    declared = data.get("slots") or []
    if not isinstance(declared, list) or set(declared) != set(values):
        raise SwmctlError(f"{path}: declares slots {declared}, the task gives {sorted(values)}")
    subgoals = data.get("subgoals")
    if not isinstance(subgoals, list) or not subgoals:
        raise SwmctlError(f"{path}: subgoals must be a non-empty list")
    from swmctl.data.saqa.questions import WORLDS

    if world not in WORLDS:
        raise SwmctlError(f"{path}: unknown world {world!r}: choose one of {', '.join(WORLDS)}")
    obj_text = WORLDS[world].object_text
    text_values = {k: (" and ".join(obj_text(str(x)) for x in v) if isinstance(v, (list, tuple)) else obj_text(str(v)))
                   for k, v in values.items()}
    out = []
    for gi, g in enumerate(subgoals):
        where = f"{path} subgoal {gi + 1}"
        g = _checked_mapping(g, _SUBGOAL_KEYS, where)
        thr = check_done_threshold(g.get("done_threshold", 0.9), f"{where}: done_threshold")
        undo = g.get("undo_threshold")
        if undo is not None:
            undo = check_undo_threshold(undo, thr, f"{where}: undo_threshold")
        items = g.get("questions")
        if not isinstance(items, list) or not items:
            raise SwmctlError(f"{where}: questions must be a non-empty list")
        terms: list[Term] = []
        for qi, q in enumerate(items):
            qwhere = f"{where} question {qi + 1}"
            q = _checked_mapping(q, _QUESTION_KEYS, qwhere)
            desired = _answer(q.get("answer"), qwhere)
            weight = _weight(q.get("weight"), qwhere)
            done = bool(q.get("done", False))
            each = q.get("each")
            if each is None:
                terms.append(Term(_render_question(q, values, world, qwhere), desired, weight, done))
                continue
            members = values.get(each)
            if not isinstance(members, (list, tuple)) or not members:
                raise SwmctlError(f"{qwhere}: each: {each!r} must name a list slot with at least one value")
            for m in members:  # one question per member; the weight is shared among them
                terms.append(Term(_render_question(q, {**values, each: m}, world, qwhere),
                                  desired, weight / len(members), done))
        if not any(t.done for t in terms):
            raise SwmctlError(f"{where}: no question is marked done: true (the completion test)")
        objective = g.get("objective")
        if objective is not None and objective not in OBJECTIVES:
            raise SwmctlError(f"{where}: objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
        name = _PLACEHOLDER.sub(lambda m: text_values.get(m.group(1), m.group(0)),
                                str(g.get("name", f"subgoal {gi + 1}")))
        out.append(Subgoal(name, tuple(terms), float(thr), objective, undo))
    return world, tuple(out)


# -- task names -> family files ------------------------------------------------------------------
def task_families(world: str, task: str, info: Mapping[str, Any] | None = None) -> list[tuple[str, dict[str, Any]]]:
    """(family, slot values) for each stage of ``task``; ``info`` (the env's reset info) names the
    avoid blocks a ``separate_<block>`` task drew at reset."""
    if world == "langtable":
        from swmctl.envs.langtable.tasks import parse_task

        parsed = parse_task(task)
        if parsed.random_avoid:
            avoid = None
            if info and isinstance(info.get("task"), dict):
                avoid = info["task"]["subgoals"][0].get("avoid")
            if not avoid:
                raise SwmctlError(f"task {task!r} draws its avoid blocks at reset: name them, e.g. "
                                  f"{task}_from_red_moon_and_blue_cube")
            parsed = parsed.with_avoid(tuple(avoid))
        stages = []
        for g in parsed.subgoals:
            if g.kind == "reach":
                stages.append(("reach", {"target": g.block}))
            elif g.kind == "separate":
                stages.append(("separate", {"center": g.block, "avoid": list(g.avoid)}))
            else:
                stages.append(("push", {"a": g.block, "b": g.other}))
        return stages
    if world == "ogbench":
        from swmctl.envs.ogbench_cube.tasks import CUBE_NAMES, parse_task as parse_cube_task

        t = parse_cube_task(task)
        if t.kind == "reach":
            return [("reach", {"target": CUBE_NAMES[t.cube]})]
        return [("stack", {"a": CUBE_NAMES[t.cube], "b": CUBE_NAMES[t.base]})]
    raise SwmctlError(f"unknown world {world!r}: choose langtable or ogbench")


def load_task_spec(world: str, task: str, info: Mapping[str, Any] | None = None,
                   directory: Path | None = None) -> TaskSpec:
    """The validated task spec of ``task`` in ``world`` (see the module docstring)."""
    root = Path(directory) if directory is not None else tasks_dir()
    subgoals: list[Subgoal] = []
    for family, values in task_families(world, task, info):
        path = root / world / f"{family}.yaml"
        if not path.is_file():
            raise SwmctlError(f"no task spec for {world} {family} tasks: {path} is missing")
        file_world, goals = build_subgoals(path, values)
        if file_world != world:
            raise SwmctlError(f"{path}: world is {file_world!r}, expected {world!r}")
        subgoals.extend(goals)
    return TaskSpec(task, world, tuple(subgoals))


def spec_questions(spec: TaskSpec) -> Sequence[str]:
    """Every question of every subgoal, in order (for vocabulary checks)."""
    return [q for g in spec.subgoals for q in g.questions]
