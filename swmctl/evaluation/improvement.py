"""The paper's policy-improvement tables in one resumable run: collect, train, evaluate, tabulate.

Rows (``ROWS``) are the paper's tasks: LangTable push, push with the OOD block set, multi-step
push (two push subgoals, switched by the world model's zero-horizon answers, each proposed by its
own push task's base policy), OGBench stacking and stacking with the OOD background. Columns are
``base`` (the base diffusion policy alone), ``idql``, ``avd`` and ``swm`` (the base policy's
proposals refined by planning with the semantic world model); a row lists the columns it has.
A multi-step row's base column executes its push policies' proposals unrefined, switched by the
same world-model answers as its SWM column (the base policies cannot tell a subgoal is done).

The work is a list of cells (``Cell``): collecting a task's expert demonstrations (and, for the
baselines, noisy-expert episodes), training a base policy, an IDQL agent or an AVD model, and
evaluating one (row, column) over the seeds. A finished cell leaves a done-marker
``ROOT/cells/<id>.json`` holding the key it ran with (data, configs, seeds, settings, and the keys
of the cells it depends on) and its summary; a re-run skips every cell whose marker holds the
same key, and a cell whose key changed runs again on top of its own resumable output (collect
skips finished episodes, the trainers resume from ``last/``, an evaluation from its finished
episodes: more seeds add episodes; other settings, a retrained policy or a rewritten world-model
checkpoint evaluate into a new folder ``eval/<row>/<column>_<digest>``). ``ROOT/table.md`` and
``ROOT/table.json`` are rebuilt from the markers after every cell; a cell that fails (one line)
is reported there, the cells that need it as blocked ("base policy missing"), and the run goes
on with the others.

Data: the base policy of a row trains on its task's expert demonstrations, collected in the row's
scene (``ood`` rows in the OOD scene). IDQL trains on the task's expert and noisy-expert
episodes (its rewards are the task's success). One AVD model per world trains on the expert and
noisy-expert episodes of that world's in-distribution baseline tasks (``AVD_TASKS``, whatever
rows are selected), unless a trained AVD run is given. Trained base policies and IDQL agents may
be given too (``policy_runs``, ``idql_runs``: no collect or train cell), and evaluation folders
run elsewhere with a cell's settings and weights are adopted into it (``adopt``, by fingerprint:
``runner.adopt_episodes``), so a table can be written from cells made by plain ``swmctl eval``.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from swmctl.avd.config import AVDTrainConfig
from swmctl.avd.train import train_avd
from swmctl.data.collect import collect
from swmctl.data.manifest import load_manifest
from swmctl.envs.base import CollectConfig
from swmctl.errors import SwmctlError
from swmctl.evaluation.intervals import wilson_interval
from swmctl.evaluation.paired import compare_outcomes, load_outcomes, mcnemar_exact
from swmctl.evaluation.runner import EvalConfig, adopt_episodes, evaluate
from swmctl.policies.config import PolicyTrainConfig
from swmctl.policies.idql_train import IDQLTrainConfig, train_idql
from swmctl.policies.train import train_policy
from swmctl.utils.io import atomic_path, write_json_atomic
from swmctl.utils.lock import FolderBusy, FolderLock, holder_of
from swmctl.utils.seeds import format_seed_spec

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
        return self.label + ("_ood" if self.ood else "")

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


# --- cells ----------------------------------------------------------------------------------------
@dataclass
class Cell:
    """One piece of work with a done-marker. ``key`` is what its result depends on: a marker that
    holds another key is stale and the cell runs again (resuming its own output)."""

    id: str  # e.g. "train/base/push_green_cube_to_blue_moon"
    stage: str  # collect | train | eval
    what: str  # one line for the plan
    out: Path  # the folder the work writes (locked while it runs)
    key: dict[str, Any]
    work: Callable[[], dict[str, Any]]
    deps: tuple[str, ...] = ()


@dataclass
class Entry:
    """A (row, column) of the table: the evaluation cell that fills it, or why there is none."""

    row: Row
    column: str
    cell: str | None = None
    note: str = ""  # "n/a" (the row has no such column) or what is missing


def _jsonable(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=str))


def _slug(task: str, ood: bool) -> str:
    return task + ("_ood" if ood else "")


def planner_settings_for(cfg: TableConfig, world: str) -> dict[str, Any]:
    """The SWM column's planner settings in ``world``: the paper's defaults for it plus --set."""
    from swmctl.planning.commands import planner_settings

    return planner_settings(cfg.planner, world, cfg.planner_overrides)


class Plan:
    """The cells of a table run (dependencies first) and the table's entries."""

    def __init__(self, cfg: TableConfig) -> None:
        cfg.check()
        self.cfg, self.root = cfg, Path(cfg.root).resolve()
        self.cells: dict[str, Cell] = {}
        self.entries: list[Entry] = []
        self.rows = select_rows(cfg.rows)
        self.models = {w: str(Path(p).resolve()) for w, p in cfg.models.items() if p}
        self.avd_runs = {w: str(Path(p).resolve()) for w, p in cfg.avd_runs.items() if p}
        self.policy_runs = given_runs(cfg.policy_runs, "--policy-run", {_slug(t, r.ood) for r in ROWS for t in r.policy_tasks})
        self.idql_runs = given_runs(cfg.idql_runs, "--idql-run", {r.task for r in ROWS if "idql" in r.columns})
        # checkpoints not trained here
        self.given = {*self.models.values(), *self.avd_runs.values(), *self.policy_runs.values(), *self.idql_runs.values()}
        for wanted in (("base", "swm"), ("idql",), ("avd",)):  # the paper's main comparison first
            for row in self.rows:
                for column in wanted:
                    if column in cfg.columns:
                        self.entries.append(self.entry(row, column))
        self.check_settings()
        self.adopt = self.check_adopt()
        order = {c: i for i, c in enumerate(COLUMNS)}
        rank = {r.id: i for i, r in enumerate(self.rows)}
        self.entries.sort(key=lambda e: (rank[e.row.id], order[e.column]))

    def check_settings(self) -> None:
        """Planner settings fail in one line before any work (the AVD model itself loads later)."""
        from swmctl.planning.avd import AVDPlanner
        from swmctl.planning.base import check_planner_settings, get_planner

        for world in {r.world for r in self.rows}:
            get_planner(self.cfg.planner, **planner_settings_for(self.cfg, world))
        check_planner_settings("avd", AVDPlanner, self.cfg.avd_settings)

    def check_adopt(self) -> dict[str, tuple[Path, ...]]:
        """--adopt's keys name evaluation cells of this plan and its folders exist (one line if not)."""
        cells = {e.cell for e in self.entries if e.cell}
        out = {}
        for key, folders in self.cfg.adopt.items():
            cid = f"eval/{key}"
            if cid not in cells:
                known = ", ".join(c.removeprefix("eval/") for c in cells) or "none"
                raise SwmctlError(f"--adopt {key}: not an evaluation cell of the selected rows and columns "
                                  f"(ROW/COLUMN: {known})")
            paths = tuple(Path(f).resolve() for f in folders)
            missing = [str(p) for p in paths if not p.is_dir()]
            if missing or not paths:
                raise SwmctlError(f"--adopt {key}: no such evaluation folder {', '.join(missing) or '(none given)'}")
            out[cid] = paths
        return out

    def add(self, cell: Cell) -> str:
        cell.key = _jsonable(cell.key)  # as a marker holds it
        self.cells.setdefault(cell.id, cell)
        return cell.id

    # -- collect and train ---------------------------------------------------------------------------
    def data(self, world: str, task: str, ood: bool, policy: str) -> str:
        """The collect cell of ``policy`` (expert | noisy) episodes of a task."""
        seeds = self.cfg.demos if policy == "expert" else self.cfg.suboptimal
        ccfg = CollectConfig(env=world, policy=policy, task=task, ood=ood, max_steps=self.cfg.collect_max_steps)
        out = self.root / "data" / world / f"{_slug(task, ood)}_{policy}"

        def work() -> dict[str, Any]:
            rep = collect(ccfg, list(seeds), out, workers=self.cfg.workers)
            if rep.interrupted:
                raise KeyboardInterrupt
            eps = load_manifest(out)["episodes"]
            return {"episodes": len(seeds), "successes": sum(bool(eps[str(s)]["success"]) for s in seeds)}

        return self.add(Cell(f"collect/{world}/{_slug(task, ood)}_{policy}", "collect",
                             f"{len(seeds)} {policy} episodes of {task}{' (ood)' if ood else ''}", out,
                             {"collect": ccfg.to_dict(), "seeds": format_seed_spec(list(seeds))}, work))

    def trained(self, cid: str, what: str, out: Path, deps: Sequence[str], config: Any, task: str | None,
                train: Callable[[list[str]], dict[str, Any]], keep: Callable[[dict[str, Any]], dict[str, Any]]) -> str:
        """A train cell: ``train(data folders)`` runs (or resumes) the trainer into ``out``; its
        summary's time and steps, and what ``keep`` picks, go into the marker."""
        data = [str(self.cells[d].out) for d in deps]

        def work() -> dict[str, Any]:
            s = train(data)
            if s["interrupted"]:  # stopped by Ctrl-C: not done, the re-run resumes it
                raise KeyboardInterrupt
            return {"train_s": round(s["elapsed_s"], 1), "steps": s["step"], **keep(s)}

        key = {"data": data, **({"task": task} if task else {}), "config": config.to_dict(),
               "after": {d: self.cells[d].key for d in deps}}
        return self.add(Cell(cid, "train", what, out, key, work, tuple(deps)))

    def base_policy(self, world: str, task: str, ood: bool) -> tuple[str | None, str]:
        """(the train cell of a task's base policy or None for a given run, the run folder)."""
        if _slug(task, ood) in self.policy_runs:
            return None, self.policy_runs[_slug(task, ood)]
        out, tcfg = self.root / "policies" / _slug(task, ood), PolicyTrainConfig.from_dict(self.cfg.policy_train)
        return self.trained(f"train/base/{_slug(task, ood)}", f"base policy of {task}", out,
                            [self.data(world, task, ood, "expert")], tcfg, task,
                            lambda data: train_policy(data, task, out, tcfg, progress=self.cfg.progress),
                            lambda s: {"best_val_loss": s["best_val_loss"], "episodes": s["episodes"]}), str(out)

    def idql(self, world: str, task: str) -> tuple[str | None, str]:
        """(the train cell of a task's IDQL agent or None for a given run, the run folder)."""
        if task in self.idql_runs:
            return None, self.idql_runs[task]
        out, tcfg = self.root / "idql" / task, IDQLTrainConfig.from_dict(self.cfg.idql_train)
        return self.trained(f"train/idql/{task}", f"IDQL agent of {task}", out,
                            [self.data(world, task, False, p) for p in ("expert", "noisy")], tcfg, task,
                            lambda data: train_idql(data, task, out, tcfg, progress=self.cfg.progress),
                            lambda s: {"transitions": s["transitions"], "successes": s["successes"]}), str(out)

    def avd(self, world: str) -> tuple[str | None, str]:
        """(the AVD train cell or None for a given run, the AVD run folder)."""
        if world in self.avd_runs:
            return None, self.avd_runs[world]
        out, tcfg = self.root / "avd" / world, AVDTrainConfig.from_dict(self.cfg.avd_train)
        deps = [self.data(world, t, False, p) for t in AVD_TASKS[world] for p in ("expert", "noisy")]
        return self.trained(f"train/avd/{world}", f"AVD model of {world}", out, deps, tcfg, None,
                            lambda data: train_avd(data, out, tcfg, progress=self.cfg.progress),
                            lambda s: {"pairs": s["pairs"], "val_psnr": s["last_record"].get("val_psnr")}), str(out)

    # -- evaluate ------------------------------------------------------------------------------------
    def entry(self, row: Row, column: str) -> Entry:
        """The entry of (row, column) and the cells it needs.

        The evaluation folder is named by a digest of everything but the seeds (settings, the
        cells it depends on, the world model's file time), so other settings or a retrained
        policy evaluate afresh next to the old results, and more seeds resume the same folder.
        """
        if column not in row.columns:
            return Entry(row, column, note="n/a")
        model = self.models.get(row.world)
        needs_model = column in ("swm", "avd") or (column == "base" and row.multistep)
        if needs_model and not model:
            return Entry(row, column, note=f"no world model (--model-{row.world})")
        kw, deps = self.agent(row, column)
        common = dict(world=row.world, task=row.task, seeds=tuple(self.cfg.seeds), ood=row.ood,
                      model=model if needs_model else None, max_steps=self.cfg.eval_max_steps)
        if row.multistep:
            common["done_threshold"] = self.cfg.done_threshold
        if needs_model and row.switches_subgoals:  # only an agent with a world model judges its subgoals
            common["undo_threshold"] = self.cfg.undo_threshold
        named = (common["model"], kw["planner_settings"].get("avd"), kw.get("policy"), *kw.get("subgoal_policies", ()))
        given = [p for p in named if p and p in self.given]
        after = {"after": {d: self.cells[d].key for d in deps}, "files": {p: _modified(p) for p in given}}
        out = self.root / "eval" / row.id / f"{column}_{_digest([EvalConfig(**common, **kw).identity(), after])}"
        if column == "avd":
            kw["planner_settings"]["strips_dir"] = str(out / "avd_strips")
        ecfg = EvalConfig(**common, **kw)
        ecfg.check()
        cid = f"eval/{row.id}/{column}"

        def work() -> dict[str, Any]:
            adopted = adopt_episodes(ecfg, out, self.adopt[cid]) if cid in self.adopt else None
            info = evaluate(ecfg, out, workers=self.cfg.workers, videos=self.cfg.videos)
            agg = info["aggregated"]
            kept = {k: agg[k] for k in ("episodes", "successes", "pc_success", "ci95", "plan_s_per_chunk",
                                        "decide_s_per_chunk", "eval_ep_s",
                                        "first_subgoal_done", "subgoal_switches", "premature_switches", "missed_switches", "subgoal_reverts",
                                        "median_switch_delay_steps", "failures_to_go")
                    if k in agg}
            if adopted is None:
                return kept
            return {**kept, "adopted_episodes": adopted[0], "adopted_wall_s": adopted[1]}

        key = {"eval": ecfg.identity(), "seeds": format_seed_spec(list(ecfg.seeds)), **after}
        cell = self.add(Cell(cid, "eval", f"{COLUMN_TITLES[column]} on {row.id}", out, key, work, tuple(deps)))
        return Entry(row, column, cell)

    def agent(self, row: Row, column: str) -> tuple[dict[str, Any], list[str]]:
        """The EvalConfig fields of a column's agent (planner, settings, proposer) and the cells they need."""
        if column == "idql":
            idql_cell, idql_run = self.idql(row.world, row.task)
            return ({"planner": "idql", "planner_settings": dict(self.cfg.idql_settings), "policy": idql_run},
                    [idql_cell] if idql_cell else [])
        bases = [self.base_policy(row.world, t, row.ood) for t in row.policy_tasks]
        deps = [c for c, _ in bases if c]
        policies = tuple(run for _, run in bases)
        # multi-step: the current subgoal's push policy proposes
        kw: dict[str, Any] = {"subgoal_policies": policies} if len(policies) > 1 else {"policy": policies[0]}
        if column == "base":
            kw.update(planner=None, planner_settings={})
        elif column == "swm":
            kw.update(planner=self.cfg.planner, planner_settings=planner_settings_for(self.cfg, row.world),
                      proposals=self.cfg.proposals, objective=self.cfg.objective)
        else:  # avd
            avd_cell, avd_run = self.avd(row.world)
            deps += [avd_cell] if avd_cell else []
            kw.update(planner="avd", proposals=self.cfg.avd_proposals,
                      planner_settings={**self.cfg.avd_settings, "avd": avd_run})
        return kw, deps


def given_runs(runs: dict[str, str], flag: str, known: set[str]) -> dict[str, str]:
    """Trained runs given by task (``flag TASK=RUN``): known tasks, existing folders, absolute paths."""
    out = {}
    for task, run in runs.items():
        if task not in known:
            raise SwmctlError(f"{flag} {task}=...: not a task of the table (known: {', '.join(sorted(known))})")
        if not Path(run).is_dir():
            raise SwmctlError(f"{flag} {task}={run}: no such run folder")
        out[task] = str(Path(run).resolve())
    return out


def _digest(obj: Any) -> str:
    return hashlib.sha1(json.dumps(_jsonable(obj), sort_keys=True).encode()).hexdigest()[:10]


def _modified(folder: str) -> int | None:
    """The modification time (ns) of a checkpoint folder's weights (``best/``, ``last/`` or itself)."""
    for sub in ("best", "last", "."):
        p = Path(folder) / sub / "model.safetensors"
        if p.is_file():
            return p.stat().st_mtime_ns
    return None


# --- markers and states -----------------------------------------------------------------------------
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
        write_json_atomic(self.path(cell), {"id": cell.id, "key": cell.key, "result": _jsonable(result),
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


# --- the table ------------------------------------------------------------------------------------
MISSING = {"train/base": "base policy missing", "train/idql": "IDQL agent missing", "train/avd": "AVD model missing",
           "collect": "data missing"}


def _first_missing(plan: Plan, markers: Markers, cell_id: str) -> tuple[str, str, str]:
    """Follow a blocked cell's first dependency that is not done, down to the cell that is not
    blocked itself: (that cell, its state, why)."""
    state, why = cell_state(plan, markers, cell_id)
    while state == "blocked" and why in plan.cells:
        cell_id = why
        state, why = cell_state(plan, markers, cell_id)
    return cell_id, state, why


def _blocked_note(plan: Plan, markers: Markers, cell_id: str) -> tuple[str, str]:
    """What a blocked cell lacks and why: ('base policy missing', 'train/base/X failed: ...')."""
    first = cell_state(plan, markers, cell_id)[1]  # the dependency that is not done names what is missing
    cell_id, state, why = _first_missing(plan, markers, cell_id)
    kind = next((v for k, v in MISSING.items() if first.startswith(k)), first)
    return kind, f"{cell_id} {state}{': ' + why if why else ''}"


def entry_json(plan: Plan, markers: Markers, e: Entry) -> dict[str, Any]:
    """A table cell as data: the evaluation's numbers when done, else its state and what it lacks."""
    if e.cell is None:
        return {"status": e.note}
    state, why = cell_state(plan, markers, e.cell)
    if state == "done":
        return {"status": "done", **(markers.result(plan.cells[e.cell]) or {})}
    if state == "blocked":
        missing, note = _blocked_note(plan, markers, e.cell)
        return {"status": state, "missing": missing, "note": note}
    return {"status": state, **({"note": why} if why else {})}


def entry_text(cell: dict[str, Any]) -> str:
    """A table cell in Markdown: '12% [6, 24] 6/50, 0.15 s', or its state ('to do', 'base policy missing')."""
    status = cell["status"]
    if status != "done":
        return {"n/a": "–", "blocked": cell.get("missing", status)}.get(status, status)
    lo, hi = cell["ci95"]
    plan, decide = cell.get("plan_s_per_chunk"), cell.get("decide_s_per_chunk")
    plan_s = "" if plan is None else f", {plan:.2f} s"
    if decide is not None:  # the agent's whole time per chunk, proposals included
        plan_s = f", {decide:.2f} s" if plan is None else f"{plan_s} ({decide:.2f} s in all)"
    paired = cell.get("vs_base")
    vs = "" if paired is None else f"; {paired['only']} / {paired['only_base']} (p {paired['p_value']:.2g})"
    return f"{cell['pc_success']:.0f}% [{lo:.0f}, {hi:.0f}] {cell['successes']}/{cell['episodes']}{plan_s}{vs}"


def add_paired_with_base(plan: Plan, row: Row, cells: dict[str, dict[str, Any]]) -> None:
    """Give each finished non-base cell of a row ``vs_base``: the seeds it alone won, those the
    row's base alone won, and the exact McNemar p-value (both ran the same seeds: paired)."""
    folder = {e.column: plan.cells[e.cell].out for e in plan.entries if e.row == row and e.cell}
    if cells.get("base", {}).get("status") != "done":
        return
    seeds = set(plan.cfg.seeds)

    def outcomes(column: str) -> dict[int, bool]:
        return {s: ok for s, ok in load_outcomes(folder[column]).items() if s in seeds}

    base = outcomes("base")
    for column, cell in cells.items():
        if column != "base" and cell.get("status") == "done":
            c = compare_outcomes(outcomes(column), base)
            cell["vs_base"] = {"only": len(c.only_a), "only_base": len(c.only_b), "p_value": c.p_value}


def table_json(plan: Plan, markers: Markers) -> dict[str, Any]:
    """The table as data: settings, per row its cells and base policies' training, averages, work time."""
    cfg = plan.cfg
    from swmctl.planning.base import get_planner

    worlds = sorted({r.world for r in plan.rows})
    rows = []
    for row in plan.rows:
        policies = []
        for t in row.policy_tasks:
            cid = f"train/base/{_slug(t, row.ood)}"
            res = markers.result(plan.cells[cid]) if cid in plan.cells else None
            given = plan.policy_runs.get(_slug(t, row.ood))
            policies.append({"task": t, "ood": row.ood, **({"status": "given", "run": given} if given else
                                                           {"status": "done", **res} if res else
                                                           {"status": "missing"})})
        cells = {e.column: entry_json(plan, markers, e) for e in plan.entries if e.row == row}
        add_paired_with_base(plan, row, cells)
        rows.append({"id": row.id, "group": row.group, "label": row.label, "task": row.task, "world": row.world,
                     "ood": row.ood, "base_policies": policies, "cells": cells})
    averages: dict[str, dict[str, dict[str, Any]]] = {}
    for group in GROUPS:
        for column in cfg.columns:
            vals = [r["cells"][column] for r in rows if r["group"] == group and column in r["cells"]]
            if vals and all(v["status"] == "done" for v in vals):
                k, n = sum(v["successes"] for v in vals), sum(v["episodes"] for v in vals)
                lo, hi = wilson_interval(k, n)
                averages.setdefault(group, {})[column] = {"pc_success": round(100.0 * k / n, 2),
                                                          "ci95": [round(100 * lo, 2), round(100 * hi, 2)],
                                                          "successes": k, "episodes": n}
                if all("vs_base" in v for v in vals):  # pooled over the group's rows: the seeds stay paired
                    only, only_base = (sum(v["vs_base"][k] for v in vals) for k in ("only", "only_base"))
                    averages[group][column]["vs_base"] = {"only": only, "only_base": only_base,
                                                          "p_value": mcnemar_exact(only, only_base)}
    states = [cell_state(plan, markers, c)[0] for c in plan.cells]
    # per cell, for the sums below; adopted episodes count with the seconds they took where they ran
    spent = {cid: markers.wall_s(c) + ((markers.result(c) or {}).get("adopted_wall_s") or 0.0)
             for cid, c in plan.cells.items()}
    return {
        "seeds": format_seed_spec(list(cfg.seeds)), "episodes_per_cell": len(cfg.seeds), "interval": "wilson 95%",
        "columns": list(cfg.columns), "models": {w: plan.models.get(w) for w in worlds},
        "swm_planner": {"name": cfg.planner, "proposals": cfg.proposals, "objective": cfg.objective or "per subgoal spec",
                        "overrides": cfg.planner_overrides,
                        # None: each spec's (the paper's completion test at 0.9, no going back)
                        "done_threshold": cfg.done_threshold, "undo_threshold": cfg.undo_threshold,
                        "settings": {w: vars(get_planner(cfg.planner, **planner_settings_for(cfg, w)))
                                     for w in worlds}},
        "idql": {"settings": cfg.idql_settings, "train": cfg.idql_train, "runs": plan.idql_runs},
        "avd": {"settings": cfg.avd_settings, "proposals": cfg.avd_proposals, "runs": plan.avd_runs,
                "train": cfg.avd_train, "data_tasks": {w: list(AVD_TASKS[w]) for w in worlds}},
        "base_policy_train": cfg.policy_train, "base_policy_runs": plan.policy_runs, "demos": format_seed_spec(list(cfg.demos)),
        "suboptimal": format_seed_spec(list(cfg.suboptimal)), "eval_max_steps": cfg.eval_max_steps,
        "rows": rows, "averages": averages,
        "cells": {s: states.count(s) for s in ("done", "running", "to do", "failed", "blocked") if s in states},
        # the sum over cells of the seconds spent on them (across resumes): the table's wall time
        "work_s": round(sum(spent.values()), 1),
        # what dominates it: the same sum per stage, and per evaluation column
        "work_s_by_stage": {stage: round(sum(spent[c.id] for c in plan.cells.values() if c.stage == stage), 1)
                            for stage in STAGES},
        "work_s_by_column": {column: round(sum(spent[e.cell] for e in plan.entries if e.column == column and e.cell), 1)
                             for column in dict.fromkeys(e.column for e in plan.entries)},
    }


def table_markdown(t: dict[str, Any]) -> str:
    cols = t["columns"]
    length = "" if t.get("eval_max_steps") is None else f", episodes of {t['eval_max_steps']} steps"
    lines = [f"# Policy improvement: success over {t['episodes_per_cell']} seeds ({t['seeds']}){length}", "",
             "Each cell: success % [95% Wilson interval] successes/episodes, plan seconds per chunk (in brackets: "
             "the agent's whole time per chunk, proposals and completion test included; the base and IDQL, "
             "which do not plan, show that alone); after a column other than the base: the seeds it alone won "
             "/ the row's base alone won on the same seeds (exact McNemar p), pooled over the rows in the "
             "averages.", ""]
    for group, title in GROUP_TITLES.items():
        rows = [r for r in t["rows"] if r["group"] == group]
        if not rows:
            continue
        lines += [f"## {title}", "", "| task | base policy: steps (min) | " + " | ".join(COLUMN_TITLES[c] for c in cols)
                  + " |", "|---" * (len(cols) + 2) + "|"]
        for r in rows:
            train = ", ".join(f"{p['steps']} ({p['train_s'] / 60:.1f})" if p["status"] == "done" else
                              "given" if p["status"] == "given" else "missing" for p in r["base_policies"])
            name = r["label"] if r["label"] == r["task"] else f"{r['label']}: {r['task']}"
            lines.append(f"| {name} | {train} | " + " | ".join(entry_text(r["cells"][c]) for c in cols) + " |")
        avg = t["averages"].get(group, {})
        if avg:
            lines += ["", "Average: " + ", ".join(
                f"{COLUMN_TITLES[c]} {a['pc_success']:.1f}% [{a['ci95'][0]:.0f}, {a['ci95'][1]:.0f}]"
                + (f" ({a['vs_base']['only']} / {a['vs_base']['only_base']}, p {a['vs_base']['p_value']:.2g})"
                   if "vs_base" in a else "") for c, a in avg.items())]
        lines.append("")
    p = t["swm_planner"]
    objective = f", objective {p['objective']}" if p["objective"] != "per subgoal spec" else ""
    settings = "".join(f"; {w}: " + ", ".join(f"{k}={v}" for k, v in s.items())
                       for w, s in p["settings"].items() if s)  # a planner without settings (select) shows none
    tests = "".join(f", {what} {p[key]}" for key, what in (("done_threshold", "subgoal done above"),
                                                           ("undo_threshold", "undone below"))
                    if p.get(key) is not None)
    lines += [f"SWM planner: {p['name']}, {p['proposals']} proposal(s){objective}{tests}{settings}",
        f"Cells: {', '.join(f'{n} {s}' for s, n in t['cells'].items())}; work time {t['work_s'] / 3600:.2f} h "
        f"({', '.join(f'{k} {v / 3600:.2f} h' for k, v in t['work_s_by_stage'].items())}; evaluation by column: "
        f"{', '.join(f'{k} {v / 3600:.2f} h' for k, v in t['work_s_by_column'].items())}).", ""]
    return "\n".join(lines)


def write_table(plan: Plan, markers: Markers) -> dict[str, Any]:
    t = table_json(plan, markers)
    write_json_atomic(plan.root / "table.json", t)
    with atomic_path(plan.root / "table.md") as tmp:
        tmp.write_text(table_markdown(t))
    return t


# --- running ----------------------------------------------------------------------------------------
def describe(plan: Plan, markers: Markers | None = None) -> list[str]:
    """One line per cell: its state and what it does (the --dry-run output)."""
    markers = markers or Markers(plan.root)
    lines = []
    for cid, cell in plan.cells.items():
        state, why = cell_state(plan, markers, cid)
        waits = why if why.startswith("stage ") else f"waits for {why}"  # a dependency, or --stages
        note = {"blocked": f"  [{waits}]", "running": f"  [another lane: {why}]"}.get(state, "")
        if cid in plan.adopt and state != "done":  # what is left to run is what the folders lack
            seeds = set(plan.cfg.seeds)
            have = {int(p.stem.removeprefix("seed_")) for f in plan.adopt[cid] for p in (f / "episodes").glob("seed_*.json")
                    if p.stem.removeprefix("seed_").isdigit()} & seeds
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
                if _first_missing(plan, markers, cid)[1] == "running":  # waits on another lane's cell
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


def parse_list(text: str | Sequence[str]) -> tuple[str, ...]:
    """'a,b' or ['a', 'b,c'] -> ('a', 'b', 'c')."""
    items = [text] if isinstance(text, str) else list(text)
    return tuple(p.strip() for item in items for p in item.split(",") if p.strip())
