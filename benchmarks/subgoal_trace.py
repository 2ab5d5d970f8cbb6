"""Trace the completion test through closed-loop episodes: at every decision, the world model's done
score of each subgoal (its zero-horizon answers), the subgoal the agent is on, and the env's own
(privileged) subgoal progress.

It shows what the switching counts of an evaluation (premature, missed, reverts) hide: whether the
model saw a drop, how long the agent stayed on a subgoal the env already judged done, and what the
agent did after going back. Any task with several subgoals (OGBench stacking, LangTable multi-step):

    MUJOCO_GL=egl python benchmarks/subgoal_trace.py --task stack_blue_yellow \\
        --policy runs/table/policies/stack_blue_yellow --model swmctl/pretrained/swm_ogbench \\
        --planner select --proposals 16 --seeds 7004 [--undo-threshold 0.1] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Sequence

from swmctl.errors import SwmctlError


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add = ap.add_argument
    add("--task", required=True, help="a task of several subgoals, e.g. stack_blue_yellow")
    add("--model", required=True, help="world-model run folder (its answers judge the subgoals)")
    add("--policy", action="append", default=[], help="base-policy run folder (once, or once per subgoal)")
    add("--planner", default="select", choices=("select", "gradient", "mppi", "none"))
    add("--proposals", type=int, default=16, help="base-policy samples per plan")
    add("--seeds", default="7004", help="episode seeds, e.g. 7000-7003")
    add("--ood", action="store_true", help="the out-of-distribution scene")
    add("--max-steps", type=int, default=None)
    add("--done-threshold", type=float, default=None, help="completion test for every subgoal (default: the spec's)")
    add("--undo-threshold", type=float, default=None, help="go back below this (default: the spec's)")
    add("--json", action="store_true", help="print one JSON object per episode")
    return ap


def trace_episode(cfg: Any, seed: int) -> dict[str, Any]:
    """One episode of ``cfg`` with a row per decision: (step, done score per subgoal, subgoal before
    and after the completion test, the env's subgoal progress)."""
    from swmctl.evaluation.envs import make_eval_env
    from swmctl.evaluation.runner import build_agent, run_episode
    from swmctl.planning.agent import Decision, zero_horizon_p_yes

    agent, env = build_agent(cfg), make_eval_env(cfg.world, cfg.task, cfg.ood, cfg.max_steps)
    rows: list[dict[str, Any]] = []
    last_info: dict[str, Any] = {}
    # (step, env subgoal) at every step where the env's progress changes: a grasp that starts and
    # ends between two decisions never reaches the completion test, which only reads decision frames
    env_changes: list[tuple[int, int]] = []
    observed = [0]  # frames seen: the env step of the next one is observed - 1
    observe = agent.observe

    def observe_and_keep(frame: Any, info: dict[str, Any] | None = None) -> None:
        last_info.clear()
        last_info.update(info or {})
        progress = int(last_info.get("subgoal_index", -1))
        if progress != (env_changes[-1][1] if env_changes else 0):
            env_changes.append((observed[0], progress))
        observed[0] += 1
        observe(frame, info)

    def trace(decision: Decision) -> None:
        scores = [round(g.done_score(zero_horizon_p_yes(agent.model, g.questions, decision.features)), 4)
                  for g in agent.spec.subgoals]
        rows.append({"step": decision.step, "done_scores": scores, "subgoal_before": decision.subgoal_before,
                     "subgoal": decision.subgoal, "env_subgoal": int(last_info.get("subgoal_index", -1))})

    agent.observe = observe_and_keep  # this instance only: the env's progress arrives with each step
    agent.on_decision = trace
    rec = run_episode(cfg, seed, env, agent)
    env.close()
    return {"seed": seed, "success": rec["success"], "steps": rec["steps"], "decisions": rows,
            "env_changes": env_changes,
            "between_decisions": between_decisions(rows, env_changes, rec["steps"], len(agent.spec.subgoals))}


def between_decisions(rows: Sequence[dict[str, Any]], changes: Sequence[tuple[int, int]], steps: int,
                      subgoals: int) -> int:
    """How many spells of env progress (a non-final subgoal the env judged done, from a change up
    to the next) began and ended without a decision frame inside them: the completion test never
    saw them. (Progress ``subgoals``, the task done, ends the episode: nothing left to test.)"""
    decided = [r["step"] for r in rows]
    missed = 0
    for i, (start, progress) in enumerate(changes):
        end = changes[i + 1][0] if i + 1 < len(changes) else steps + 1
        if 0 < progress < subgoals and not any(start <= d < end for d in decided):
            missed += 1
    return missed


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        from swmctl.evaluation.runner import EvalConfig
        from swmctl.model.commands import resolve_checkpoint
        from swmctl.policies.proposer import resolve_policy_checkpoint
        from swmctl.pretrained import world_of_task
        from swmctl.utils.seeds import parse_seed_spec

        model = resolve_checkpoint(args.model)
        policies = [str(resolve_policy_checkpoint(p)) for p in args.policy]
        planner = None if args.planner == "none" else args.planner
        cfg = EvalConfig(world=world_of_task(args.task), task=args.task, seeds=tuple(parse_seed_spec(args.seeds)),
                         model=str(model), policy=policies[0] if len(policies) == 1 else None,
                         subgoal_policies=tuple(policies) if len(policies) > 1 else (), planner=planner,
                         ood=args.ood, proposals=args.proposals if policies else 1, max_steps=args.max_steps,
                         done_threshold=args.done_threshold, undo_threshold=args.undo_threshold)
        cfg.check()
        if len(cfg.task_spec().subgoals) < 2:
            raise SwmctlError(f"{args.task} has one subgoal: nothing to switch")
        for seed in cfg.seeds:
            out = trace_episode(cfg, seed)
            if args.json:
                print(json.dumps(out))
                continue
            print(f"seed {seed}: success {out['success']} in {out['steps']} steps; env progress changes "
                  f"(step, subgoal) {out['env_changes']}, {out['between_decisions']} spell(s) between decisions")
            print("  step  done scores       subgoal  env")
            for r in out["decisions"]:
                move = f"{r['subgoal_before']}->{r['subgoal']}" if r["subgoal"] != r["subgoal_before"] else f"{r['subgoal']}"
                print(f"  {r['step']:4d}  {' '.join(f'{s:.3f}' for s in r['done_scores']):16s}  {move:7s}  "
                      f"{r['env_subgoal']}")
    except SwmctlError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
