"""Where each cell stands: the done-markers under ``ROOT/cells``, this run's failures, and what a
blocked cell waits for."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from swmctl.evaluation.improvement.plan import Cell, Plan, to_jsonable
from swmctl.utils.io import write_json_atomic
from swmctl.utils.lock import holder_of


class Markers:
    """The done-markers under ``ROOT/cells`` and the failures of this run."""

    def __init__(self, root: Path) -> None:
        self.dir = root / "cells"
        self.failed: dict[str, str] = {}

    def path(self, cell: Cell, suffix: str = ".json") -> Path:
        return self.dir / (cell.id + suffix)

    def result(self, cell: Cell) -> dict[str, Any] | None:
        """The marker's result if the cell is done with its current key, else None."""
        p = self.path(cell)
        try:
            marker = json.loads(p.read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(marker, dict) or marker.get("key") != cell.key:
            return None
        return marker.get("result")

    def wall_s(self, cell: Cell) -> float:
        """Seconds spent on the cell: its marker's, or the sum of its unfinished tries so far."""
        for suffix, field_name in ((".json", "wall_s"), (".spent.json", "spent_s")):
            try:
                return float(json.loads(self.path(cell, suffix).read_text())[field_name])
            except (OSError, ValueError, KeyError, TypeError):
                continue
        return 0.0

    def finish(self, cell: Cell, result: dict[str, Any], wall_s: float) -> None:
        write_json_atomic(self.path(cell), {"id": cell.id, "key": cell.key, "result": to_jsonable(result),
                                            "wall_s": round(wall_s, 2)})
        self.path(cell, ".spent.json").unlink(missing_ok=True)

    def spent(self, cell: Cell, wall_s: float) -> None:
        write_json_atomic(self.path(cell, ".spent.json"), {"spent_s": round(wall_s, 2)})


def cell_state(plan: Plan, markers: Markers, cell_id: str) -> tuple[str, str]:
    """(done | to do | running | failed | blocked, why): running is another lane's (why: its pid),
    blocked names the first dependency not done."""
    cell = plan.cells[cell_id]
    if markers.result(cell) is not None:
        return "done", ""
    if cell_id in markers.failed:
        return "failed", markers.failed[cell_id]
    holder = holder_of(cell.out)
    if holder is not None:
        return "running", f"pid {holder.get('pid', '?')}"
    for d in cell.deps:
        state, _ = cell_state(plan, markers, d)
        if state != "done":
            return "blocked", d
    if cell.stage not in plan.cfg.stages:
        return "blocked", f"stage {cell.stage} not run (--stages)"
    return "to do", ""


# --- what a blocked cell lacks -------------------------------------------------------------------
MISSING = {"train/base": "base policy missing", "train/idql": "IDQL agent missing", "train/avd": "AVD model missing",
           "collect": "data missing"}


def first_missing(plan: Plan, markers: Markers, cell_id: str) -> tuple[str, str, str]:
    """Follow a blocked cell's first dependency that is not done, down to the cell that is not
    blocked itself: (that cell, its state, why)."""
    state, why = cell_state(plan, markers, cell_id)
    while state == "blocked" and why in plan.cells:
        cell_id = why
        state, why = cell_state(plan, markers, cell_id)
    return cell_id, state, why


def blocked_note(plan: Plan, markers: Markers, cell_id: str) -> tuple[str, str]:
    """What a blocked cell lacks and why: ('base policy missing', 'train/base/X failed: ...')."""
    first = cell_state(plan, markers, cell_id)[1]  # the dependency that is not done names what is missing
    cell_id, state, why = first_missing(plan, markers, cell_id)
    kind = next((v for k, v in MISSING.items() if first.startswith(k)), first)
    return kind, f"{cell_id} {state}{': ' + why if why else ''}"
