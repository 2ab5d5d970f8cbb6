"""The table's rows: the paper's tasks by group, the columns each has, who proposes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

from swmctl.errors import SwmctlError
from swmctl.pretrained import OOD_SUFFIX  # a row id, like a shipped OOD base, is <task>_ood

COLUMNS = ("base", "idql", "avd", "swm")
COLUMN_TITLES = {"base": "base", "idql": "IDQL", "avd": "AVD", "swm": "SWM"}
STAGES = ("collect", "train", "eval")
GROUP_TITLES = {"push": "LangTable push", "ood": "LangTable push, OOD block set",
                "multistep": "LangTable multi-step push", "stack": "OGBench stacking",
                "stack_ood": "OGBench stacking, OOD background"}
GROUPS = tuple(GROUP_TITLES)


@dataclass(frozen=True)
class Row:
    """One row of the table: a task in a scene, the columns it has, and who proposes."""

    group: str
    label: str  # what the table shows: the task name, or MS1..MS4
    world: str
    task: str
    ood: bool = False
    columns: tuple[str, ...] = COLUMNS
    subtasks: tuple[str, ...] = ()  # multi-step: the push task of each subgoal; its base policy proposes

    @property
    def id(self) -> str:
        return self.label + (OOD_SUFFIX if self.ood else "")

    @property
    def multistep(self) -> bool:
        """Several subgoals, switched by the world model's completion test."""
        return bool(self.subtasks)

    @property
    def switches_subgoals(self) -> bool:
        """The task's spec has several subgoals (multi-step; OGBench stacking: grasp, then place):
        an agent with a world model judges when to switch."""
        from swmctl.planning.spec import load_task_spec

        return len(load_task_spec(self.world, self.task).subgoals) > 1

    @property
    def policy_tasks(self) -> tuple[str, ...]:
        """The tasks whose base policies propose (one per subgoal for a multi-step row)."""
        return self.subtasks or (self.task,)


def _push(a: str, b: str) -> str:
    return f"push_{a}_to_{b}"


def _then(first: str, second: str) -> str:
    return first + "_then_" + second.removeprefix("push_")


PUSH = (_push("green_cube", "blue_moon"), _push("red_moon", "green_star"), _push("red_pentagon", "blue_moon"),
        _push("yellow_pentagon", "red_moon"), _push("yellow_star", "blue_cube"))
PUSH_OOD = (_push("blue_star", "red_cube"), _push("yellow_moon", "purple_cube"))
MULTISTEP = {"MS1": (PUSH[2], PUSH[3]), "MS2": (PUSH[4], PUSH[3]), "MS3": (PUSH[4], PUSH[2]), "MS4": (PUSH[0], PUSH[3])}
STACK = ("stack_blue_yellow", "stack_blue_green", "stack_yellow_red")
STACK_OOD = ("stack_red_green", "stack_blue_yellow")
AVD_TASKS = {"langtable": PUSH, "ogbench": STACK}  # the AVD model's training data, per world
NO_IDQL = ("base", "avd", "swm")

ROWS: tuple[Row, ...] = (
    *(Row("push", t, "langtable", t) for t in PUSH),
    *(Row("ood", t, "langtable", t, ood=True, columns=NO_IDQL) for t in PUSH_OOD),
    *(Row("multistep", name, "langtable", _then(*subs), columns=("base", "swm"), subtasks=subs)
      for name, subs in MULTISTEP.items()),
    *(Row("stack", t, "ogbench", t) for t in STACK),
    *(Row("stack_ood", t, "ogbench", t, ood=True, columns=NO_IDQL) for t in STACK_OOD),
)


def select_rows(names: Iterable[str]) -> list[Row]:
    """The rows named by group (push, ood, multistep, stack, stack_ood) or by row id, in table order."""
    wanted = {n.strip() for n in names if n.strip()}
    known = set(GROUPS) | {r.id for r in ROWS}
    unknown = sorted(wanted - known)
    if unknown:
        raise SwmctlError(f"--rows: unknown {', '.join(unknown)}; use groups {', '.join(GROUPS)} or row ids "
                          f"such as {ROWS[0].id}, MS1, {ROWS[-1].id}")
    return [r for r in ROWS if r.group in wanted or r.id in wanted]
