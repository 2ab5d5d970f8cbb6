"""What rendering only the frames an agent reads saves in a closed-loop evaluation.

The evaluation runner renders, by default, only the last ``frames_needed`` frames of each
executed chunk (the base policy's observation steps, or the one frame a planner and the
completion test read) where the env can skip its camera. This benchmark runs the same episodes
both ways, side by side in one process, and prints the seconds per episode, the ratio, and
whether the episodes agree (success, steps, the final privileged state):

    python benchmarks/eval_frames.py                                   # both worlds, shipped base policies
    python benchmarks/eval_frames.py --world ogbench --seeds 6000-6002 --model swmctl/pretrained/swm_ogbench

Without ``--model`` the base policy acts alone (the table's base column); with it, the SWM column's
default planner (gradient from the best of 8 proposals) plans over its proposals.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any, Sequence

import numpy as np

from swmctl.errors import SwmctlError

TASKS = {"langtable": "push_red_moon_to_blue_cube", "ogbench": "stack_blue_yellow"}


def final_state(env: Any, world: str) -> dict[str, np.ndarray]:
    if world == "langtable":
        return {k: np.asarray(v) for k, v in env.state().items()}
    return {k: np.asarray(env.sim_reading[1][k]) for k in ("qpos", "qvel")}


def run(world: str, seeds: Sequence[int], model: str | None, policy: str | None, max_steps: int | None) -> dict[str, Any]:
    from swmctl.evaluation.envs import make_eval_env
    from swmctl.evaluation.runner import EvalConfig, build_agent, run_episode
    from swmctl.pretrained import policy_path

    task = TASKS[world]
    if policy is None:
        shipped = policy_path(task)
        if shipped is None:
            raise SwmctlError(f"no base policy is shipped for {task}: pass --policy RUN")
        policy = str(shipped)
    cfg = EvalConfig(world=world, task=task, seeds=tuple(seeds), model=model, policy=policy,
                     planner="gradient" if model else None, proposals=8 if model else 1, max_steps=max_steps)
    cfg.check()
    agent = build_agent(cfg)
    out: dict[str, Any] = {"world": world, "task": task, "policy": policy, "model": model, "episodes": []}
    for seed in seeds:
        row: dict[str, Any] = {"seed": int(seed)}
        states = {}
        for mode, on_demand in (("every_frame", False), ("on_demand", True)):
            env = make_eval_env(world, task, max_steps=max_steps)
            t0 = time.perf_counter()
            rec = run_episode(cfg, seed, env, agent, frames_on_demand=on_demand)
            row[mode] = {"s": round(time.perf_counter() - t0, 3), "success": rec["success"], "steps": rec["steps"]}
            states[mode] = final_state(env, world)
            env.close()
        row["same_episode"] = bool(row["every_frame"]["success"] == row["on_demand"]["success"]
                                   and row["every_frame"]["steps"] == row["on_demand"]["steps"]
                                   and all(np.array_equal(states["every_frame"][k], states["on_demand"][k])
                                           for k in states["every_frame"]))
        out["episodes"].append(row)
    full = sum(e["every_frame"]["s"] for e in out["episodes"])
    lazy = sum(e["on_demand"]["s"] for e in out["episodes"])
    steps = sum(e["every_frame"]["steps"] for e in out["episodes"])
    out.update(every_frame_s_per_episode=round(full / len(seeds), 2), on_demand_s_per_episode=round(lazy / len(seeds), 2),
               speedup=round(full / lazy, 2), steps=steps,
               all_same=all(e["same_episode"] for e in out["episodes"]))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    from swmctl.utils.seeds import parse_seed_spec
    from swmctl.utils.threads import apply_threads

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", choices=("langtable", "ogbench", "both"), default="both")
    ap.add_argument("--seeds", default="6000-6001")
    ap.add_argument("--model", default=None, help="world model: plan over the proposals (default: the policy alone)")
    ap.add_argument("--policy", default=None, help="base policy (default: the world's shipped one)")
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        apply_threads(args.threads)
        seeds = parse_seed_spec(args.seeds)
        worlds = ("langtable", "ogbench") if args.world == "both" else (args.world,)
        if args.model and len(worlds) > 1:
            raise SwmctlError("--model is one world's: pass --world too")
        results = [run(w, seeds, args.model, args.policy if len(worlds) == 1 else None, args.max_steps) for w in worlds]
    except SwmctlError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    for r in results:
        print(f"{r['world']} {r['task']} ({'SWM over ' if r['model'] else ''}base policy {r['policy']}), "
              f"{len(r['episodes'])} episodes, {r['steps']} steps:")
        print(f"  every frame {r['every_frame_s_per_episode']:.2f} s/episode, on demand "
              f"{r['on_demand_s_per_episode']:.2f} s/episode: {r['speedup']:.2f}x; "
              f"same episodes: {'yes' if r['all_same'] else 'NO'}")
    return 0 if all(r["all_same"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
