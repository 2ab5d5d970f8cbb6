"""Running a table: every cell not done, in dependency order, beside other lanes on the same root."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Callable

from swmctl.errors import SwmctlError
from swmctl.evaluation.improvement.config import TableConfig
from swmctl.evaluation.improvement.plan import Cell, Plan, avd_strips_dir
from swmctl.evaluation.improvement.state import Markers, cell_state, first_missing
from swmctl.evaluation.improvement.table import write_table
from swmctl.evaluation.records import load_episode_records
from swmctl.evaluation.runner import EPISODES, evaluate
from swmctl.utils.lock import FolderBusy, FolderLock


def describe(plan: Plan, markers: Markers | None = None) -> list[str]:
    """One line per cell: its state and what it does (the --dry-run output)."""
    markers = markers or Markers(plan.root)
    lines = []
    for cid, cell in plan.cells.items():
        state, why = cell_state(plan, markers, cid)
        waits = why if why.startswith("stage ") else f"waits for {why}"  # a dependency, or --stages
        note = {"blocked": f"  [{waits}]", "running": f"  [another lane: {why}]"}.get(state, "")
        if cid in plan.adopt and state != "done":  # what is left to run is what the folders lack
            seeds = set(plan.cfg.seeds)  # the seeds adopt_episodes would read from them
            have = set().union(*(load_episode_records(f / EPISODES) for f in plan.adopt[cid])) & seeds
            note += f"  [adopts {len(have)} of {len(seeds)} episodes from {len(plan.adopt[cid])} folder(s)]"
        lines.append(f"{state:8s} {cid:58s} {cell.what}{note}")
    for e in plan.entries:
        if e.cell is None and e.note != "n/a":
            lines.append(f"{'missing':8s} {'eval/' + e.row.id + '/' + e.column:58s} {e.note}")
    return lines


def run_table(cfg: TableConfig, say: Callable[[str], None] = print, poll_s: float = 10.0) -> dict[str, Any]:
    """Run (or resume) every cell that is not done, rewriting the table after each; returns the table.

    Other lanes (the same command on the same root) may work beside this one: a cell whose folder
    another lane holds is skipped, and while nothing else is left this lane polls every ``poll_s``
    seconds until that cell is done (or let go: then this lane takes it)."""
    plan = Plan(cfg)
    markers = Markers(plan.root)
    plan.root.mkdir(parents=True, exist_ok=True)
    write_table(plan, markers)
    reported: set[str] = set()
    waiting_on: dict[str, str] = {}  # cell -> who holds it, for one line per wait
    n = len(plan.cells)

    def note_wait(i: int, cid: str, who: str) -> None:
        if waiting_on.get(cid) != who:
            say(f"[{i}/{n}] {cid}: running in another lane ({who})")
            waiting_on[cid] = who
    while True:
        busy, ran = False, False
        for i, cid in enumerate(plan.cells, 1):
            state, why = cell_state(plan, markers, cid)
            if state in ("done", "failed"):
                continue
            if state == "running":
                busy = True
                note_wait(i, cid, why)
                continue
            if state != "to do":
                if first_missing(plan, markers, cid)[1] == "running":  # waits on another lane's cell
                    busy = True
                elif cid not in reported:
                    say(f"[{i}/{n}] {cid}: {state}{' (' + why + ')' if why else ''}")
                    reported.add(cid)
                continue
            cell = plan.cells[cid]
            try:
                lock = FolderLock(cell.out).acquire()
            except FolderBusy as e:  # taken by another lane since our look
                busy = True
                note_wait(i, cid, f"pid {e.holder.get('pid', '?')}")
                continue
            try:
                if markers.result(cell) is not None:  # another lane finished it between our look and our lock
                    continue
                say(f"[{i}/{n}] {cid}: {cell.what}")
                _run_cell(cell, markers, say)
            finally:
                lock.release()
            write_table(plan, markers)
            ran = True
            break  # from the top again: what this cell unblocked comes first, and other lanes' news is read
        if not ran:
            if not busy:
                return write_table(plan, markers)
            time.sleep(poll_s)


def _run_cell(cell: Cell, markers: Markers, say: Callable[[str], None]) -> None:
    """Run one cell (its folder locked by the caller) and leave its marker, or its failure and time spent."""
    spent, t0 = markers.wall_s(cell), time.perf_counter()
    try:
        result = cell.work()
    except SwmctlError as e:
        markers.failed[cell.id] = str(e)
        markers.spent(cell, spent + time.perf_counter() - t0)
        say(f"  failed: {e}")
    except BaseException:
        markers.spent(cell, spent + time.perf_counter() - t0)
        raise
    else:
        markers.finish(cell, result, spent + time.perf_counter() - t0)  # while still locked: no lane redoes it


def run_part(cfg: TableConfig, row_column: str, out: Path) -> dict[str, Any]:
    """Run one evaluation cell's agent and settings on ``cfg.seeds`` into ``out`` (not the cell's
    folder), so that two lanes can split one long cell by seeds; ``--adopt ROW/COLUMN=OUT,...``
    with the table's whole seeds then copies the parts in. Needs the cell's policies trained (one
    line otherwise); resumes ``out``'s finished episodes; returns its eval_info."""
    plan = Plan(cfg)
    cid = f"eval/{row_column}"
    cell = plan.cells.get(cid)
    if cell is None or cell.eval_config is None:
        known = ", ".join(c.removeprefix("eval/") for c, v in plan.cells.items() if v.eval_config) or "none"
        raise SwmctlError(f"--part {row_column}: not an evaluation cell of the selected rows and columns "
                          f"(ROW/COLUMN: {known})")
    markers = Markers(plan.root)
    for dep in cell.deps:
        if cell_state(plan, markers, dep)[0] != "done":
            raise SwmctlError(f"--part {row_column}: {dep} is not done; run the table's collect and train stages first")
    ecfg = cell.eval_config
    if "strips_dir" in ecfg.planner_settings:  # the predicted-frame strips of the part go with its episodes
        ecfg = dataclasses.replace(ecfg, planner_settings={**ecfg.planner_settings, "strips_dir": avd_strips_dir(out)})
    lock = FolderLock(Path(out)).acquire()  # makes the folder; FolderBusy (one line) if another part runs into it
    try:
        return evaluate(ecfg, Path(out), workers=cfg.workers, videos=cfg.videos)
    finally:
        lock.release()
