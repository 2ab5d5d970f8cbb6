"""Trace the completion test through closed-loop episodes: at every decision, the world model's done
score of each subgoal (its zero-horizon answers), the subgoal the agent is on, and the env's own
(privileged) subgoal progress.

It shows what the switching counts of an evaluation (premature, missed, reverts) hide: whether the
model saw a drop, how long the agent stayed on a subgoal the env already judged done, and what the
agent did after going back. Any task with several subgoals (OGBench stacking, LangTable multi-step):

    MUJOCO_GL=egl python benchmarks/subgoal_trace.py --task stack_blue_yellow \\
        --policy runs/table/policies/stack_blue_yellow --model swmctl/pretrained/swm_ogbench \\
        --planner select --proposals 16 --seeds 7004 [--undo-threshold 0.1] [--json]

After the episodes it sums up each non-final subgoal: the spells in which the env judged it done,
by length (a one-step touch of both finger pads counts as "grasped" too), and what the completion
test read in each (no decision frame inside; read on that subgoal, passing its threshold or not;
the agent elsewhere), and frame by frame over the decisions on it the done score's AUC against
the env's truth and the share of done / not-done frames passing each threshold. With ``--json``
that summary is the last line, ``{"summary": [...]}``, after one object per episode.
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


SPELL_BINS = ((1, 1), (2, 3), (4, 9), (10, 10**9))  # steps a subgoal stayed done (a touch ... a lift)
FRAME_THRESHOLDS = (0.5, 0.7, 0.8, 0.9)


def spells(ep: dict[str, Any], subgoal: int, final: int) -> list[tuple[int, int]]:
    """The [start, end) steps of each run in which the env judged ``subgoal`` done (progress above
    it), but for a run that starts at progress ``final`` (the task done: the episode ends there)."""
    out, start = [], None
    for step, progress in ep["env_changes"]:
        if subgoal < progress < final and start is None:
            start = step
        elif progress <= subgoal and start is not None:
            out.append((start, step))
            start = None
    if start is not None:
        out.append((start, ep["steps"] + 1))
    return out


def summarise(episodes: Sequence[dict[str, Any]], subgoal: int, threshold: float, final: int) -> dict[str, Any]:
    """Over traced episodes, for one non-final subgoal: its spells by length and what the completion
    test read in each (no decision inside; read on the subgoal, by its best done score against
    ``threshold`` and 0.5; the agent on another subgoal), and frame by frame over the decisions
    taken on it the done score's AUC and the share passing each threshold, done or not."""
    import numpy as np

    from swmctl.model.metrics import group_auc

    bins = {f"{lo}-{hi}" if hi < 10**9 else f"{lo}+": {"spells": 0, "no_decision": 0, "passed": 0, "above_0.5": 0,
                                                       "at_most_0.5": 0, "agent_elsewhere": 0}
            for lo, hi in SPELL_BINS}
    scores, truth = [], []
    for ep in episodes:
        for start, end in spells(ep, subgoal, final):
            b = next(bins[k] for k, (lo, hi) in zip(bins, SPELL_BINS) if lo <= end - start <= hi)
            b["spells"] += 1
            inside = [d for d in ep["decisions"] if start <= d["step"] < end]
            read = [d["done_scores"][subgoal] for d in inside if d["subgoal_before"] == subgoal]
            if not inside:
                b["no_decision"] += 1
            elif not read:
                b["agent_elsewhere"] += 1
            else:
                best = max(read)
                b["passed" if best > threshold else "above_0.5" if best > 0.5 else "at_most_0.5"] += 1
        for d in ep["decisions"]:
            if d["subgoal_before"] == subgoal:
                scores.append(d["done_scores"][subgoal])
                truth.append(d["env_subgoal"] > subgoal)
    sc, tr = np.asarray(scores, np.float64), np.asarray(truth, bool)
    auc, pairs = group_auc(sc, tr, np.zeros(len(sc), np.int64))
    rates = {f"{t:g}": {"done_passing": float((sc[tr] > t).mean()) if tr.any() else None,
                        "not_done_passing": float((sc[~tr] > t).mean()) if (~tr).any() else None}
             for t in sorted({*FRAME_THRESHOLDS, threshold})}
    return {"subgoal": subgoal, "threshold": threshold, "spells_by_length": bins, "frames": int(len(sc)),
            "done_frames": int(tr.sum()), "auc": auc if pairs else None, "frame_rates": rates}


def print_summary(s: dict[str, Any]) -> None:
    auc = "n/a" if s["auc"] is None else f"{s['auc']:.3f}"
    print(f"subgoal {s['subgoal']}: {s['frames']} decision frames read on it, {s['done_frames']} done by the env; "
          f"AUC of the done score {auc}")
    print(f"  spell length  spells  no decision  passed {s['threshold']:g}  best 0.5-{s['threshold']:g}  "
          f"best <= 0.5  agent elsewhere")
    for name, b in s["spells_by_length"].items():
        print(f"  {name:>12}  {b['spells']:6d}  {b['no_decision']:11d}  {b['passed']:10d}  {b['above_0.5']:12d}  "
              f"{b['at_most_0.5']:11d}  {b['agent_elsewhere']:15d}")
    for t, r in s["frame_rates"].items():
        def share(v: float | None) -> str:
            return "n/a" if v is None else f"{v:.4f}"
        print(f"  threshold {t}: done frames passing {share(r['done_passing'])}, "
              f"not done passing {share(r['not_done_passing'])}")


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
        episodes = []
        for seed in cfg.seeds:
            out = trace_episode(cfg, seed)
            episodes.append(out)
            if args.json:
                print(json.dumps(out), flush=True)
                continue
            print(f"seed {seed}: success {out['success']} in {out['steps']} steps; env progress changes "
                  f"(step, subgoal) {out['env_changes']}, {out['between_decisions']} spell(s) between decisions")
            print("  step  done scores       subgoal  env")
            for r in out["decisions"]:
                move = f"{r['subgoal_before']}->{r['subgoal']}" if r["subgoal"] != r["subgoal_before"] else f"{r['subgoal']}"
                print(f"  {r['step']:4d}  {' '.join(f'{s:.3f}' for s in r['done_scores']):16s}  {move:7s}  "
                      f"{r['env_subgoal']}")
        goals = cfg.task_spec().subgoals
        summary = [summarise(episodes, i, goals[i].done_threshold, len(goals)) for i in range(len(goals) - 1)]
        if args.json:
            print(json.dumps({"summary": summary}))
        else:
            print(f"over {len(episodes)} episodes ({sum(e['success'] for e in episodes)} successes):")
            for s in summary:
                print_summary(s)
    except SwmctlError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
