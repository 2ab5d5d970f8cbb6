"""``Plan``: the cells of a table run (collect, train, evaluate), their keys, folders and work."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from swmctl.avd.config import AVDTrainConfig
from swmctl.avd.train import train_avd
from swmctl.data.collect import collect
from swmctl.data.manifest import load_manifest
from swmctl.envs.base import CollectConfig
from swmctl.errors import SwmctlError
from swmctl.evaluation.improvement.config import TableConfig, planner_settings_for
from swmctl.evaluation.improvement.rows import AVD_TASKS, COLUMN_TITLES, COLUMNS, ROWS, Row, select_rows
from swmctl.evaluation.runner import EvalConfig, adopt_episodes, evaluate
from swmctl.policies.config import PolicyTrainConfig
from swmctl.policies.idql_train import IDQLTrainConfig, train_idql
from swmctl.policies.train import train_policy
from swmctl.pretrained import OOD_SUFFIX
from swmctl.utils.seeds import format_seed_spec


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
    eval_config: EvalConfig | None = None  # an evaluation cell's settings and seeds (for a part run elsewhere)


@dataclass
class Entry:
    """A (row, column) of the table: the evaluation cell that fills it, or why there is none."""

    row: Row
    column: str
    cell: str | None = None
    note: str = ""  # "n/a" (the row has no such column) or what is missing


def to_jsonable(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=str))


def task_slug(task: str, ood: bool) -> str:
    return task + (OOD_SUFFIX if ood else "")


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
        self.policy_runs = given_runs(cfg.policy_runs, "--policy-run", {task_slug(t, r.ood) for r in ROWS for t in r.policy_tasks})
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
        cell.key = to_jsonable(cell.key)  # as a marker holds it
        self.cells.setdefault(cell.id, cell)
        return cell.id

    # -- collect and train ---------------------------------------------------------------------------
    def data(self, world: str, task: str, ood: bool, policy: str) -> str:
        """The collect cell of ``policy`` (expert | noisy) episodes of a task."""
        seeds = self.cfg.demos if policy == "expert" else self.cfg.suboptimal
        ccfg = CollectConfig(env=world, policy=policy, task=task, ood=ood, max_steps=self.cfg.collect_max_steps)
        out = self.root / "data" / world / f"{task_slug(task, ood)}_{policy}"

        def work() -> dict[str, Any]:
            rep = collect(ccfg, list(seeds), out, workers=self.cfg.workers)
            if rep.interrupted:
                raise KeyboardInterrupt
            eps = load_manifest(out)["episodes"]
            return {"episodes": len(seeds), "successes": sum(bool(eps[str(s)]["success"]) for s in seeds)}

        return self.add(Cell(f"collect/{world}/{task_slug(task, ood)}_{policy}", "collect",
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
        if task_slug(task, ood) in self.policy_runs:
            return None, self.policy_runs[task_slug(task, ood)]
        out, tcfg = self.root / "policies" / task_slug(task, ood), PolicyTrainConfig.from_dict(self.cfg.policy_train)
        return self.trained(f"train/base/{task_slug(task, ood)}", f"base policy of {task}", out,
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
        if needs_model and row.switches_subgoals:  # only an agent with a world model judges its subgoals
            common["done_threshold"] = self.cfg.done_threshold
            common["undo_threshold"] = self.cfg.undo_threshold
        named = (common["model"], kw["planner_settings"].get("avd"), kw.get("policy"), *kw.get("subgoal_policies", ()))
        given = [p for p in named if p and p in self.given]
        after = {"after": {d: self.cells[d].key for d in deps}, "files": {p: _modified(p) for p in given}}
        out = self.root / "eval" / row.id / f"{column}_{_digest([EvalConfig(**common, **kw).identity(), after])}"
        if column == "avd":
            kw["planner_settings"]["strips_dir"] = avd_strips_dir(out)
        ecfg = EvalConfig(**common, **kw)
        ecfg.check()
        cid = f"eval/{row.id}/{column}"

        def work() -> dict[str, Any]:
            adopted = adopt_episodes(ecfg, out, self.adopt[cid]) if cid in self.adopt else None
            info = evaluate(ecfg, out, workers=self.cfg.workers, videos=self.cfg.videos)
            agg = info["aggregated"]
            kept = {k: agg[k] for k in ("episodes", "successes", "pc_success", "ci95", "plan_s_per_chunk",
                                        "decide_s_per_chunk", "eval_ep_s",
                                        "first_subgoal_done", "subgoal_switches", "premature_switches", "missed_switches", "missed_at_a_decision",
                                        "subgoal_reverts",
                                        "median_switch_delay_steps", "failures_to_go")
                    if k in agg}
            if adopted is None:
                return kept
            return {**kept, "adopted_episodes": adopted[0], "adopted_wall_s": adopted[1]}

        key = {"eval": ecfg.identity(), "seeds": format_seed_spec(list(ecfg.seeds)), **after}
        cell = self.add(Cell(cid, "eval", f"{COLUMN_TITLES[column]} on {row.id}", out, key, work, tuple(deps), ecfg))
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


def avd_strips_dir(folder: Path) -> str:
    """Where an AVD evaluation into ``folder`` (a cell's, or a part's) saves its predicted-frame strips."""
    return str(Path(folder).resolve() / "avd_strips")


def _digest(obj: Any) -> str:
    return hashlib.sha1(json.dumps(to_jsonable(obj), sort_keys=True).encode()).hexdigest()[:10]


def _modified(folder: str) -> int | None:
    """The modification time (ns) of a checkpoint folder's weights (``best/``, ``last/`` or itself)."""
    for sub in ("best", "last", "."):
        p = Path(folder) / sub / "model.safetensors"
        if p.is_file():
            return p.stat().st_mtime_ns
    return None
