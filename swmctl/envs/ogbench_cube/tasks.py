"""Task names of the OGBench cube world and their parsing.

Grammar (``_cube`` after a colour is optional, ``on`` is optional)::

    reach_<colour>                e.g. reach_red, reach_red_cube
    stack_<colour A>_<colour B>   stack A on B, e.g. stack_blue_yellow, stack_blue_cube_on_yellow_cube

Colours: red (cube 0), blue (1), yellow (2), green (3). The canonical name (stored in episode
attrs) is the short form: ``reach_red``, ``stack_blue_yellow``.
"""

from __future__ import annotations

from dataclasses import dataclass

from swmctl.errors import SwmctlError

CUBE_NAMES: tuple[str, ...] = ("red", "blue", "yellow", "green")
KINDS = ("reach", "stack")


@dataclass(frozen=True)
class Task:
    """A parsed task: ``kind`` and the cube indices it names (A, and B for stack)."""

    kind: str  # "reach" | "stack"
    cube: int  # the cube to reach, or the cube A to put on top
    base: int | None = None  # stack: the cube B that A goes on

    @property
    def name(self) -> str:
        if self.kind == "reach":
            return f"reach_{CUBE_NAMES[self.cube]}"
        assert self.base is not None
        return f"stack_{CUBE_NAMES[self.cube]}_{CUBE_NAMES[self.base]}"


def valid_task_help() -> str:
    cols = "|".join(CUBE_NAMES)
    return f"reach_<{cols}>[_cube] or stack_<A>[_cube][_on]_<B>[_cube] with A != B, e.g. reach_red, stack_blue_yellow"


def parse_task(name: str) -> Task:
    """Parse a task name (see module docstring); unknown names raise a one-line SwmctlError."""
    tokens = [t for t in name.strip().lower().split("_") if t]
    bad = SwmctlError(f"unknown OGBench task {name!r}: valid tasks are {valid_task_help()}")
    if not tokens or tokens[0] not in KINDS:
        raise bad
    kind, rest = tokens[0], tokens[1:]
    colours: list[str] = []
    for i, t in enumerate(rest):
        if t == "cube" and i > 0 and rest[i - 1] in CUBE_NAMES:
            continue  # "red_cube"
        if t == "on" and kind == "stack" and len(colours) == 1:
            continue
        if t not in CUBE_NAMES:
            raise SwmctlError(f"unknown cube colour {t!r} in task {name!r}: colours are {', '.join(CUBE_NAMES)}; "
                              f"valid tasks are {valid_task_help()}")
        colours.append(t)
    if kind == "reach" and len(colours) == 1:
        return Task("reach", CUBE_NAMES.index(colours[0]))
    if kind == "stack" and len(colours) == 2 and colours[0] != colours[1]:
        return Task("stack", CUBE_NAMES.index(colours[0]), CUBE_NAMES.index(colours[1]))
    raise bad
