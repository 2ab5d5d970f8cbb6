"""The paper's policy-improvement tables in one resumable command: collect -> train -> evaluate ->
table, for LangTable push (and its OOD block set, and the multi-step tasks) and OGBench stacking
(and its OOD background), with the columns base | IDQL | AVD | SWM.

    python benchmarks/policy_improvement.py --model-langtable runs/lt --model-ogbench runs/og \
        --root runs/table [--rows push,ood,multistep,stack,stack_ood] [--columns base,idql,avd,swm] \
        [--seeds 6000-6049] [--workers 2] [--planner gradient|mppi] [--proposals N] [--set k=v] [--dry-run]

``shipped`` in place of a run folder (``--model-ogbench shipped``, ``--avd-ogbench shipped``,
``--policy-run TASK=shipped``, ``TASK_ood=shipped`` for an OOD row's own base) takes the checkpoint
packaged in swmctl/pretrained/; a bare ``--policy-run shipped`` takes every shipped base policy
whose task (or OOD row) is a row of the table.

Cells made elsewhere join the table: ``--policy-run TASK=RUN`` and ``--idql-run TASK=RUN`` use
trained runs instead of collecting and training, and ``--adopt ROW/COLUMN=DIR[,DIR]`` copies the
episodes of ``swmctl eval`` folders into that cell (only if they ran with the cell's settings and
the same weights, checked by fingerprint), so ``--stages eval`` writes the table without
replaying them. ``--dry-run`` names each cell's ROW/COLUMN.

One long evaluation cell on two lanes (AVD: ~2 s per chunk): ``--part ROW/COLUMN=DIR --seeds
6000-6024`` runs only that cell's agent and settings on those seeds into DIR, the other lane the
other seeds into its own DIR; then ``--stages eval --adopt ROW/COLUMN=DIR1,DIR2`` (the whole
``--seeds``) adopts both and writes the table.

Every stage is a cell with a done-marker under ROOT/cells: re-running skips finished cells and
resumes the unfinished one (collect skips finished episodes, training resumes from last/, the
evaluation from its finished episodes). ``--dry-run`` prints the cells (done / to do / blocked)
and runs nothing. ROOT/table.md and ROOT/table.json are rewritten after every cell. ``--rows``
takes groups or row ids (a task name, ``<task>_ood``, MS1..MS4); ``--stages collect,train``
stops before evaluating, ``--stages eval`` evaluates what is trained and reports the rest as
missing. Rows and cells: see swmctl/evaluation/improvement/ (rows.py, plan.py).

Two cores, two lanes: start the same command twice on the same root (``--workers 1`` each). Each
lane takes the next cell no other lane holds, waits while the rest hold on the other's work, and
every cell runs once; ``--dry-run`` shows the other lane's cells as "running".
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

from swmctl.errors import SwmctlError
from swmctl.evaluation.improvement import COLUMNS, GROUPS, STAGES, Markers, Plan, TableConfig, describe, parse_list
from swmctl.evaluation.improvement import run_part, run_table, table_markdown
from swmctl.utils.seeds import format_seed_spec, parse_seed_spec


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add = ap.add_argument
    add("--root", required=True, help="folder for data, policies, evaluations, cells/ and the table")
    add("--model-langtable", "--model", default=None,
        help="LangTable world-model run folder, or 'shipped' for the packaged one")
    add("--model-ogbench", default=None, help="OGBench world-model run folder, or 'shipped'")
    add("--rows", default=",".join(GROUPS), help=f"groups ({', '.join(GROUPS)}) and/or row ids")
    add("--columns", default=",".join(COLUMNS), help="which of base,idql,avd,swm to fill")
    add("--stages", default=",".join(STAGES), help="which of collect,train,eval to run")
    add("--seeds", default="6000-6049", help="evaluation seeds (every cell)")
    add("--demos", default="0-299", help="expert demonstration seeds per task")
    add("--suboptimal", default="300-599", help="noisy-expert episode seeds per task (IDQL and AVD data)")
    add("--collect-max-steps", type=int, default=None, help="episode length of the collections (default: the world's)")
    add("--eval-max-steps", type=int, default=None, help="episode length of the evaluations (default: the world's)")
    add("--train-minutes", type=float, default=None, help="base-policy wall-clock budget (default 10)")
    add("--train-steps", type=int, default=None, help="base-policy step budget (equal training whatever the load)")
    for kind in ("policy", "idql", "avd"):
        add(f"--{kind}-config", default=None, help=f"{kind} training YAML (as for swmctl train --kind {kind})")
    add("--train-set", action="append", default=[], metavar="KIND.KEY=VALUE",
        help="a training option of policy, idql or avd, e.g. idql.max_minutes=30")
    add("--planner", default="gradient", choices=("gradient", "mppi", "select"),
        help="the SWM column's planner (select: the best of --proposals base-policy samples, unrefined)")
    add("--proposals", type=int, default=1, help="base-policy samples per plan of the SWM column")
    add("--set", action="append", default=[], help="SWM planner setting key=value (default: the paper's)")
    add("--objective", choices=("logprob", "prob"), default=None,
        help="the SWM column's planning value (default: each subgoal's spec, logprob unless it says prob; "
             "prob measured better for gradient over a base policy)")
    add("--done-threshold", type=float, default=None,
        help="the completion threshold of the rows that switch subgoals (multi-step; stacking: grasp, then "
             "place) (default: each spec's, the paper's 0.9; benchmarks/completion_test.py measures it)")
    add("--undo-threshold", type=float, default=None,
        help="the rows that switch subgoals (multi-step, stacking): go back to a passed subgoal when the "
             "model's zero-horizon answers fall below this (default: each spec's)")
    add("--idql-set", action="append", default=[], help="IDQL setting (samples=N)")
    add("--avd-set", action="append", default=[], help="AVD planner setting key=value")
    add("--avd-proposals", type=int, default=16, help="base-policy samples per AVD plan")
    add("--avd-langtable", default=None,
        help="a trained LangTable AVD run, or 'shipped' for the packaged one (skips AVD training)")
    add("--avd-ogbench", default=None, help="a trained OGBench AVD run, or 'shipped' (skips AVD training)")
    add("--policy-run", action="append", default=[], metavar="TASK=RUN",
        help="a trained base policy for TASK (TASK_ood for the OOD scene's) instead of collecting and training one; "
             "TASK=shipped for the packaged one, a bare 'shipped' for every packaged base of the table's tasks")
    add("--idql-run", action="append", default=[], metavar="TASK=RUN", help="a trained IDQL agent for TASK")
    add("--adopt", action="append", default=[], metavar="ROW/COLUMN=DIR[,DIR...]",
        help="evaluation folders run elsewhere (swmctl eval) with this cell's settings and weights: their "
             "episodes are copied in, not run again; a folder with other settings or weights is refused")
    add("--part", default=None, metavar="ROW/COLUMN=DIR",
        help="run only this evaluation cell's agent on --seeds into DIR (a lane's share of a long cell, "
             "for --adopt later); its policies must be trained")
    add("--workers", type=int, default=2)
    add("--videos", type=int, default=1, help="videos per evaluation cell")
    add("--dry-run", action="store_true", help="print the cells (done / to do) and run nothing")
    add("--no-progress", action="store_true")
    add("--poll", type=float, default=10.0, help="seconds between looks at cells another lane is running")
    return ap


def train_options(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """Per kind (policy, idql, avd): its YAML's options, then --train-minutes / --train-steps
    (policy only), then --train-set."""
    from swmctl.planning.commands import parse_settings
    from swmctl.utils.io import read_yaml_mapping

    out = {kind: read_yaml_mapping(getattr(args, f"{kind}_config")) if getattr(args, f"{kind}_config") else {}
           for kind in ("policy", "idql", "avd")}
    budget = {"max_minutes": args.train_minutes, "max_steps": args.train_steps}
    out["policy"] = {"threads": 1, "max_minutes": 10.0, **out["policy"],
                     **{k: v for k, v in budget.items() if v is not None}}
    for key, value in parse_settings(args.train_set).items():
        kind, _, name = key.partition(".")
        if kind not in out or not name:
            raise SwmctlError(f"--train-set {key}=...: use KIND.KEY=VALUE with KIND policy, idql or avd")
        out[kind][name] = value
    return out


SHIPPED = "shipped"  # a checkpoint flag's value that names the package's own checkpoint


def shipped_or_path(value: str | None, world: str, kind: str) -> str | None:
    """``value`` of --model-WORLD / --avd-WORLD: None, a path, or 'shipped' resolved to the
    packaged checkpoint (a one-line error if the package has none for ``world``)."""
    from swmctl import pretrained

    if value != SHIPPED:
        return value
    path = pretrained.world_model_path(world) if kind == "model" else pretrained.avd_path(world)
    if path is None:
        raise SwmctlError(f"--{kind}-{world} shipped: no {'world model' if kind == 'model' else 'AVD'} "
                          f"is shipped for {world}; pass a run folder")
    return str(path)


def policy_runs(values: Sequence[str]) -> dict[str, str]:
    """--policy-run's values: TASK=RUN, TASK=shipped (the packaged base of TASK; TASK_ood=shipped
    the one trained in TASK's OOD scene), and a bare 'shipped' (every packaged base whose task,
    or OOD row, is one of the table's; explicit ones win)."""
    from swmctl import pretrained
    from swmctl.evaluation.improvement.plan import task_slug
    from swmctl.evaluation.improvement.rows import ROWS

    # the packaged base of a row's task slug is policy_<slug>: policy_<task>_ood for an OOD row
    out = named_values([v for v in values if v.strip() != SHIPPED], "--policy-run")
    for task, run in out.items():
        if run == SHIPPED:
            path = pretrained.policy_path(task)
            if path is None:
                raise SwmctlError(f"--policy-run {task}=shipped: no base policy is shipped for {task}; pass a run folder")
            out[task] = str(path)
    if any(v.strip() == SHIPPED for v in values):
        slugs = {task_slug(t, r.ood) for r in ROWS for t in r.policy_tasks}
        for slug in sorted(slugs - set(out)):
            path = pretrained.policy_path(slug)
            if path is not None:
                out[slug] = str(path)
    return out


def named_values(values: Sequence[str], flag: str) -> dict[str, str]:
    """['A=x', 'B=y'] -> {'A': 'x', 'B': 'y'} (one line for a value without '=' or a name given twice)."""
    out: dict[str, str] = {}
    for item in values:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise SwmctlError(f"{flag} {item!r}: use NAME=VALUE")
        if name.strip() in out:
            raise SwmctlError(f"{flag}: {name.strip()} given twice")
        out[name.strip()] = value.strip()
    return out


def config_from_args(args: argparse.Namespace) -> TableConfig:
    from swmctl.model.commands import resolve_checkpoint
    from swmctl.planning.commands import parse_settings

    given = {(kind, w): shipped_or_path(getattr(args, f"{kind}_{w}"), w, kind)
             for kind in ("model", "avd") for w in ("langtable", "ogbench")}
    models = {w: str(resolve_checkpoint(Path(given["model", w])).resolve())
              for w in ("langtable", "ogbench") if given["model", w]}
    train = train_options(args)
    return TableConfig(
        root=Path(args.root), models=models, rows=parse_list(args.rows), columns=parse_list(args.columns),
        stages=parse_list(args.stages), seeds=tuple(parse_seed_spec(args.seeds)),
        demos=tuple(parse_seed_spec(args.demos)), suboptimal=tuple(parse_seed_spec(args.suboptimal)),
        collect_max_steps=args.collect_max_steps, eval_max_steps=args.eval_max_steps, policy_train=train["policy"],
        idql_train=train["idql"], avd_train=train["avd"], planner=args.planner,
        planner_overrides=parse_settings(args.set), proposals=args.proposals, objective=args.objective,
        done_threshold=args.done_threshold, undo_threshold=args.undo_threshold,
        idql_settings=parse_settings(args.idql_set), avd_settings=parse_settings(args.avd_set),
        avd_proposals=args.avd_proposals,
        avd_runs={w: given["avd", w] for w in ("langtable", "ogbench") if given["avd", w]},
        policy_runs=policy_runs(args.policy_run), idql_runs=named_values(args.idql_run, "--idql-run"),
        adopt={k: parse_list(v) for k, v in named_values(args.adopt, "--adopt").items()},
        workers=args.workers, videos=args.videos, progress=not args.no_progress)


def part(cfg: TableConfig, value: str) -> int:
    """--part ROW/COLUMN=DIR: that cell's evaluation on cfg.seeds into DIR, and how to adopt it."""
    (row_column, folder), = named_values([value], "--part").items()
    info = run_part(cfg, row_column, Path(folder))
    agg = info["aggregated"]
    print(f"{row_column} on seeds {format_seed_spec(list(cfg.seeds))}: {agg['successes']}/{agg['episodes']} into {folder}")
    print(f"adopt with: --stages eval --adopt {row_column}={folder},<the other parts> (and the table's whole --seeds)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        if not args.poll > 0:
            raise SwmctlError(f"--poll must be > 0 seconds, got {args.poll}")
        cfg = config_from_args(args)
        if args.dry_run:
            plan = Plan(cfg)
            print(f"plan for {plan.root} ({len(plan.cells)} cells):")
            print("\n".join(describe(plan, Markers(plan.root))))
            return 0
        if args.part:
            return part(cfg, args.part)
        table = run_table(cfg, poll_s=args.poll)
    except SwmctlError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("stopped; re-run the same command to resume", file=sys.stderr)
        return 130
    print(table_markdown(table))
    print(f"wrote {Path(cfg.root) / 'table.md'} and table.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
