"""Rich progress bars for long jobs."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Any, Callable, Iterator

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


@contextmanager
def collect_progress(total: int, enabled: bool = True) -> Iterator[Callable[[dict[str, Any], Any], None]]:
    """A progress bar for ``collect``: episodes, steps/s and success so far (none if not ``enabled``)."""
    progress = Progress(
        TextColumn("[bold]collect"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=Console(stderr=True),
        transient=False, disable=not enabled,
    )
    t0 = time.perf_counter()
    with progress:
        task = progress.add_task("collect", total=total, info="")
        started = False

        def on_episode(res: dict[str, Any], report: Any) -> None:
            nonlocal started
            if not started:
                progress.update(task, completed=report.skipped)
                started = True
            dt = max(time.perf_counter() - t0, 1e-9)
            progress.update(task, advance=1, info=f"{report.steps / dt:7.1f} steps/s  success {report.successes}/{report.collected}")

        yield on_episode


@contextmanager
def count_progress(label: str, total: int, enabled: bool = True) -> Iterator[Callable[[Any], None]]:
    """A plain bar of ``total`` items; the callback advances it by one (none if not ``enabled``)."""
    progress = Progress(
        TextColumn(f"[bold]{label}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("ETA"),
        TimeRemainingColumn(), console=Console(stderr=True), transient=False, disable=not enabled,
    )
    with progress:
        task = progress.add_task(label, total=total)
        yield lambda _item: progress.update(task, advance=1)
