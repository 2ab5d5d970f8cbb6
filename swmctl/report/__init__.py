"""``swmctl report``: one static HTML page over eval folders, training runs and eval-only JSON files."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from swmctl.errors import SwmctlError
from swmctl.report.collect import ReportInputs, collect_inputs
from swmctl.utils.io import atomic_path

__all__ = ["ReportInputs", "collect_inputs", "write_report"]


def write_report(paths: Sequence[str | Path], out: str | Path) -> Path:
    """Read ``paths`` and write the page to ``out`` atomically; returns ``out``."""
    from swmctl.report.html import render

    out = Path(out)
    if out.is_dir():
        raise SwmctlError(f"--out {out} is a folder; name the page, e.g. {out / 'report.html'}")
    inputs = collect_inputs(paths)
    page = render(inputs, out.parent if str(out.parent) else Path("."))
    with atomic_path(out, suffix=".partial.html") as tmp:
        tmp.write_text(page, encoding="utf-8")
    return out
