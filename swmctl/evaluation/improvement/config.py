"""``TableConfig``: everything a table run depends on, checked at the boundary."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from swmctl.errors import SwmctlError
from swmctl.evaluation.improvement.rows import COLUMNS, GROUPS, STAGES

@dataclass
class TableConfig:
    """Everything the table run depends on. Counts are parameters so that tests can shrink them."""

    root: Path
    models: dict[str, str | None] = field(default_factory=dict)  # world -> world-model checkpoint
    rows: tuple[str, ...] = GROUPS
    columns: tuple[str, ...] = COLUMNS
    seeds: tuple[int, ...] = tuple(range(6000, 6050))
    demos: tuple[int, ...] = tuple(range(300))  # expert demonstrations per task
    suboptimal: tuple[int, ...] = tuple(range(300, 600))  # noisy-expert episodes per task (IDQL, AVD)
    collect_max_steps: int | None = None  # None: the world's episode length
    eval_max_steps: int | None = None
    policy_train: dict[str, Any] = field(default_factory=lambda: {"max_minutes": 10.0, "threads": 1})
    idql_train: dict[str, Any] = field(default_factory=dict)
    avd_train: dict[str, Any] = field(default_factory=dict)
    planner: str = "gradient"  # the SWM column's planner
    planner_overrides: dict[str, Any] = field(default_factory=dict)
    proposals: int = 1
    objective: str | None = None  # the SWM column's planning value (None: each subgoal's spec, as --objective)
    # the multi-step rows' completion threshold, base and SWM columns (None: each spec's, the paper's 0.9);
    # single-subgoal rows never test completion, so their cells keep their identity
    done_threshold: float | None = None
    # the rows that switch subgoals (multi-step, stacking): go back to a passed subgoal whose done
    # score falls below this (None: each spec's)
    undo_threshold: float | None = None
    idql_settings: dict[str, Any] = field(default_factory=dict)
    avd_settings: dict[str, Any] = field(default_factory=dict)
    avd_proposals: int = 16
    avd_runs: dict[str, str] = field(default_factory=dict)  # world -> a trained AVD run (no AVD training)
    # trained runs to use instead of training them here: base policies by task (``<task>_ood`` for
    # the OOD scene's), IDQL agents by task
    policy_runs: dict[str, str] = field(default_factory=dict)
    idql_runs: dict[str, str] = field(default_factory=dict)
    # "<row id>/<column>" -> evaluation folders run elsewhere with this cell's settings and weights:
    # their episodes are copied into the cell's folder instead of being run again (adopt_episodes)
    adopt: dict[str, tuple[str, ...]] = field(default_factory=dict)
    stages: tuple[str, ...] = STAGES
    workers: int = 2
    videos: int = 0
    progress: bool = True

    def check(self) -> None:
        for name, values, known in (("--columns", self.columns, COLUMNS), ("--stages", self.stages, STAGES)):
            bad = sorted(set(values) - set(known))
            if bad:
                raise SwmctlError(f"{name}: unknown {', '.join(bad)}; choose from {', '.join(known)}")
        if self.planner not in ("gradient", "mppi", "select"):
            raise SwmctlError(f"--planner must be gradient, mppi or select, got {self.planner!r}")
        from swmctl.planning.spec import check_done_threshold, check_objective, check_undo_threshold

        check_objective(self.objective)
        if self.done_threshold is not None:
            check_done_threshold(self.done_threshold, "--done-threshold")
        if self.undo_threshold is not None:
            check_undo_threshold(self.undo_threshold, self.done_threshold or 1.0, "--undo-threshold")
        for name in ("proposals", "avd_proposals", "workers"):
            if getattr(self, name) < 1:
                raise SwmctlError(f"--{name.replace('_', '-')} must be >= 1")
        if self.planner == "select" and self.proposals < 2:
            raise SwmctlError("--planner select picks the best of --proposals base-policy samples: give --proposals N >= 2")
        if set(self.idql_settings) - {"samples"}:
            raise SwmctlError(f"--idql-set: unknown {', '.join(sorted(set(self.idql_settings) - {'samples'}))} "
                              "(known: samples)")
        if not self.seeds or not self.demos:
            raise SwmctlError("--seeds and --demos must name at least one seed each")


def planner_settings_for(cfg: TableConfig, world: str) -> dict[str, Any]:
    """The SWM column's planner settings in ``world``: the paper's defaults for it plus --set."""
    from swmctl.planning.commands import planner_settings

    return planner_settings(cfg.planner, world, cfg.planner_overrides)


def parse_list(text: str | Sequence[str]) -> tuple[str, ...]:
    """'a,b' or ['a', 'b,c'] -> ('a', 'b', 'c')."""
    items = [text] if isinstance(text, str) else list(text)
    return tuple(p.strip() for item in items for p in item.split(",") if p.strip())
