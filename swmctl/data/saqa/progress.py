"""A rich progress bar for ``make-saqa``: episodes done, rows and rows/s."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Callable, Iterator

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


@contextmanager
def saqa_progress(enabled: bool = True) -> Iterator[tuple[Callable[[int], None], Callable[[int, int], None]]]:
    """Yield ``(on_start, on_episode)`` callbacks for :func:`~swmctl.data.saqa.generate.make_saqa`."""
    progress = Progress(TextColumn("[bold]make-saqa"), BarColumn(), MofNCompleteColumn(),
                        TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TextColumn("ETA"),
                        TimeRemainingColumn(), console=Console(stderr=True), disable=not enabled)
    t0 = time.perf_counter()
    task = progress.add_task("episodes", total=None, info="")

    def on_start(total: int) -> None:
        # Shown only once the inputs are validated, so an input error prints no empty bar.
        progress.update(task, total=total)
        progress.start()

    def on_episode(rows: int, episodes: int) -> None:
        dt = max(time.perf_counter() - t0, 1e-9)
        progress.update(task, completed=episodes, info=f"{rows} rows  {rows / dt:9.0f} rows/s")

    try:
        yield on_start, on_episode
    finally:
        progress.stop()
