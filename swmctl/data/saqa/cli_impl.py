"""The body of ``swmctl make-saqa`` (kept here so cli.py stays a thin option layer)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from rich.console import Console

from swmctl.errors import SwmctlError
from swmctl.data.saqa.checks import check_one_world
from swmctl.utils import validate
from swmctl.utils.lock import FolderLock
from swmctl.utils.outdirs import check_out_folder

STATS_SPLITS = {"train": ("train",), "test": ("test",), "ood": ("ood_test",), "all": None}


def _print_stats(out: Path, split: str, console: Console) -> None:
    from swmctl.data.saqa.dataset import read_counts, read_meta
    from swmctl.data.saqa.splits import SPLITS
    from swmctl.data.saqa.stats import stats_tables

    if split not in STATS_SPLITS:
        raise SwmctlError(f"--stats-split must be one of {', '.join(STATS_SPLITS)}, got {split!r}")
    meta = read_meta(out)
    counts = read_counts(out)
    splits = STATS_SPLITS[split] or SPLITS
    opts = meta.get("options", {})
    console.print(f"{out}: {meta['rows']} rows from {meta['episodes']} episodes; rows per split "
                  f"{meta['rows_by_split']}; generation-time balance: {opts.get('balance')}")
    # The table is wider than 80 columns; pipes and logs default to 80, which would truncate names.
    wide = Console(width=max(console.width, 120))
    for t in stats_tables(counts, splits):
        wide.print(t)


def run_make_saqa(data_dirs: Sequence[Path], out: Path | None, *, horizons: int, max_horizon: int, seed: int,
                  stats: bool, per_family: int, balance: bool, test_seeds: str | None,
                  test_fraction: float | None, stats_split: str = "train", progress: bool = True,
                  branches: bool = True, branch_horizons: int = 3) -> None:
    from swmctl.data.saqa.generate import SaqaOptions, make_saqa
    from swmctl.data.saqa.progress import saqa_progress
    from swmctl.data.saqa.splits import make_rule

    console = Console()
    if out is None:
        raise SwmctlError("--out SAQA_DIR is required")
    if not data_dirs:
        if stats:
            _print_stats(out, stats_split, console)
            return
        raise SwmctlError("give at least one collection folder (DATA_DIR), or --stats --out SAQA_DIR "
                          "to show the counts of an existing dataset")
    if stats and stats_split not in STATS_SPLITS:
        raise SwmctlError(f"--stats-split must be one of {', '.join(STATS_SPLITS)}, got {stats_split!r}")
    validate.count("--horizons", horizons)
    validate.count("--max-horizon", max_horizon, minimum=0)
    validate.seed("--seed", seed)
    validate.count("--per-family", per_family)
    validate.optional(validate.number, "--test-fraction", test_fraction, lo=0, hi=1)
    check_out_folder(out, "SAQA dataset")
    check_one_world(data_dirs)
    rule = make_rule(test_seeds, test_fraction)
    opts = SaqaOptions(horizons=horizons, max_horizon=max_horizon, seed=seed, per_family=per_family,
                       balance=balance, branches=branches, branch_horizons=branch_horizons)
    with FolderLock(out), saqa_progress(progress) as (on_start, on_episode):
        report = make_saqa(list(data_dirs), out, opts, rule, on_start=on_start, on_episode=on_episode)
    console.print(f"wrote {report.rows} questions from {report.episodes} episodes to {out} in "
                  f"{report.wall_s:.1f} s ({report.rows_per_s:,.0f} rows/s, {report.bytes / 1e6:.1f} MB); "
                  f"rows per split {report.rows_by_split}"
                  + (f"; {report.branch_rows} of them about counterfactual branches" if report.branch_rows else ""))
    if stats:
        _print_stats(out, stats_split, console)
