"""The paper's policy-improvement comparison in one command: base diffusion policy vs the same
policy refined by gradient planning with the world model, per LangTable push task.

For every task: collect expert demonstrations (if missing), train the base policy (if not
trained), evaluate the base policy alone and with SWM gradient planning on the same seeds, then
print one table with success rates, 95% Wilson intervals and training times. Every step is
resumable: re-running the command continues where it stopped.

    python benchmarks/policy_improvement.py --model runs/lt --root runs/improve \
        --seeds 6000-6049 --train-minutes 10 --workers 2 [--best-of 8]

``--best-of N`` adds a column: N base-policy samples per plan, all refined by gradient planning
together, the best by the world model's value executed. ``--set k=v`` changes the gradient
planner's settings (default: the paper's LangTable ones). ``--policy-config`` is a policy
training YAML (as for ``swmctl train --kind policy --config``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from swmctl.data.collect import collect
from swmctl.envs.base import CollectConfig
from swmctl.evaluation import EvalConfig, evaluate
from swmctl.model.commands import resolve_checkpoint
from swmctl.planning.commands import parse_settings, planner_settings
from swmctl.policies.config import PolicyTrainConfig
from swmctl.policies.train import train_policy
from swmctl.utils.seeds import parse_seed_spec

PAPER_TASKS = ["push_green_cube_to_blue_moon", "push_red_moon_to_green_star", "push_red_pentagon_to_blue_moon",
               "push_yellow_pentagon_to_red_moon", "push_yellow_star_to_blue_cube"]
OOD_TASKS = ["push_blue_star_to_red_cube", "push_yellow_moon_to_purple_cube"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, help="world-model run folder")
    ap.add_argument("--root", required=True, help="folder for data, policies and evaluations")
    ap.add_argument("--tasks", nargs="*", default=PAPER_TASKS + OOD_TASKS)
    ap.add_argument("--seeds", default="6000-6049", help="evaluation seeds")
    ap.add_argument("--demos", default="0-299", help="expert demonstration seeds per task")
    ap.add_argument("--train-minutes", type=float, default=10.0)
    ap.add_argument("--train-steps", type=int, default=None,
                    help="policy step budget (with --train-minutes as a cap): equal training whatever the load")
    ap.add_argument("--policy-config", default=None, help="policy training YAML")
    ap.add_argument("--best-of", type=int, nargs="*", default=[], help="extra SWM columns with N proposals")
    ap.add_argument("--set", action="append", default=[], help="gradient planner setting key=value")
    ap.add_argument("--base-only", action="store_true",
                    help="train and evaluate the base policies only (e.g. while the world model trains)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--videos", type=int, default=1)
    args = ap.parse_args()
    root = Path(args.root)
    model = resolve_checkpoint(Path(args.model))
    seeds = tuple(parse_seed_spec(args.seeds))
    settings = planner_settings("gradient", "langtable", parse_settings(args.set))
    agents = [("base", None, 1)]
    if not args.base_only:
        agents += [("swm", "gradient", 1)] + [(f"swm_best{n}", "gradient", n) for n in args.best_of]
    console = Console()
    rows = []
    for task in args.tasks:
        ood = task in OOD_TASKS
        data = root / "data" / task
        collect(CollectConfig(env="langtable", policy="expert", task=task, ood=ood), parse_seed_spec(args.demos),
                data, workers=args.workers)
        t0 = time.perf_counter()
        summary = train_policy([data], task, root / "policies" / task,
                               PolicyTrainConfig.from_yaml(args.policy_config,
                                                           {"max_minutes": args.train_minutes, "threads": 1,
                                                            "max_steps": args.train_steps}),
                               progress=True)
        console.print(f"{task}: policy trained {summary['elapsed_s'] / 60:.1f} min in total "
                      f"({time.perf_counter() - t0:.0f} s this run), held-out loss {summary['best_val_loss']:.4f}")
        results = {}
        for agent, planner, proposals in agents:
            cfg = EvalConfig(world="langtable", task=task, seeds=seeds, model=str(model) if planner else None,
                             policy=str(root / "policies" / task), planner=planner,
                             planner_settings=settings if planner else {}, ood=ood, proposals=proposals)
            results[agent] = evaluate(cfg, root / "eval" / f"{task}_{agent}", workers=args.workers,
                                      videos=args.videos)["aggregated"]
        rows.append((task, ood, (summary["elapsed_s"], summary["step"]), results))
        (root / "improvement.json").write_text(json.dumps(
            [{"task": t, "ood": o, "policy_train_s": s[0], "policy_steps": s[1], **r} for t, o, s, r in rows],
            indent=2))
    table = Table(title=f"base policy vs SWM gradient planning ({len(seeds)} seeds, 95% Wilson intervals)")
    names = [a for a, _, _ in agents]
    # wall-clock minutes depend on what else ran on the machine; the step budget is what is equal
    for col in ("task", "ood", "policy steps (min)", *names, "gain (points)"):
        table.add_column(col)
    fmt = lambda a: f"{a['pc_success']:.0f}% [{a['ci95'][0]:.0f}, {a['ci95'][1]:.0f}]"  # noqa: E731
    for task, ood, (train_s, steps), r in rows:
        gain = f"{r['swm']['pc_success'] - r['base']['pc_success']:+.0f}" if "swm" in r else "-"
        table.add_row(task, "yes" if ood else "no", f"{steps} ({train_s / 60:.1f})", *(fmt(r[n]) for n in names), gain)
    console.print(table)
    for name in names:
        vals = [r[name]["pc_success"] for _, o, _, r in rows if not o]
        if vals:
            console.print(f"{name}: average success over the in-distribution push tasks {sum(vals) / len(vals):.1f}%")


if __name__ == "__main__":
    main()
