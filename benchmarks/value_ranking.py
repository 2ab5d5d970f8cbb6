"""Does the world model rank a planner's candidate chunks the way the simulator does?

Gradient planning and best-of-N selection only help if the planning value V orders candidate
action chunks like their true outcomes. This benchmark measures that on the states a policy
visits, for LangTable push tasks:

1. run the episode from each seed (the base policy's own chunks with ``--proposer policy``, the
   task oracle with ``--proposer oracle_noise``), replanning every ``--execute`` actions;
2. at every replan, make ``--candidates`` chunks: base-policy samples (``policy``), or the
   oracle's continuation and noisy copies of it (``oracle_noise``: a policy-like spread where no
   base policy is trained yet); roll each one out from the current state in the simulator
   (physics only, a synced shadow client: :class:`swmctl.envs.langtable.branches.BranchRoller`)
   and score all of them with V (the task spec's value, one batched model call);
3. report corr(V, true gain) (how much closer the chunk brings the two blocks), how often V's
   pick beats the average candidate, and the accuracy of the "closer" and "touching" answers.

    python benchmarks/value_ranking.py --model runs/lt --tasks paper --proposer oracle_noise --seeds 6000-6005
    python benchmarks/value_ranking.py --model runs/lt --tasks push_green_cube_to_blue_moon \\
        --proposer policy --policy-root runs/improve/policies --seeds 6000-6005
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from swmctl.data.saqa.families_langtable import MOVE_DIST, TOUCH_DIST
from swmctl.envs.langtable.branches import BranchRoller
from swmctl.envs.langtable.oracles import TaskOracle
from swmctl.evaluation.envs import make_eval_env
from swmctl.model.commands import resolve_checkpoint
from swmctl.model.swm import SemanticWorldModel
from swmctl.planning.spec import load_task_spec
from swmctl.planning.value import ValueFunction
from swmctl.utils.seeds import parse_seed_spec

PAPER_PUSH = ("push_green_cube_to_blue_moon", "push_red_moon_to_green_star", "push_red_pentagon_to_blue_moon",
              "push_yellow_pentagon_to_red_moon", "push_yellow_star_to_blue_cube")


def pair_distance(xy: np.ndarray, names: list[str], a: str, b: str) -> np.ndarray:
    """Centre distance of blocks a and b in states ``xy`` (..., 8, 2)."""
    return np.linalg.norm(xy[..., names.index(a), :] - xy[..., names.index(b), :], axis=-1)


def rank_task(model: SemanticWorldModel, task: str, seeds: list[int], args: argparse.Namespace) -> dict:
    a, b = task[len("push_"):].split("_to_")
    subgoal = load_task_spec("langtable", task).subgoals[0]
    closer_q = next(i for i, q in enumerate(subgoal.questions) if "closer" in q)
    touch_q = next(i for i, q in enumerate(subgoal.questions) if "touching" in q)
    proposer = None
    if args.proposer == "policy":
        from swmctl.policies.proposer import load_proposer

        root = Path(args.policy) if args.policy else Path(args.policy_root) / task
        proposer = load_proposer(root, "langtable", 16)
        kinds = ["policy"] * args.candidates
    else:
        kinds = ["oracle"] + ["oracle_noise"] * (args.candidates - 1)
    gen = torch.Generator().manual_seed(0)
    corr, picked, average, beats = [], [], [], []
    labels: dict[str, list] = {"closer_p": [], "closer_y": [], "touch_p": [], "touch_y": []}
    t0 = time.perf_counter()
    for seed in seeds:
        env = make_eval_env("langtable", task, args.ood)
        obs, info = env.reset(seed=seed)
        names = list(info["block_names"])
        oracle = TaskOracle()
        oracle.reset(info, np.random.default_rng(seed))
        if proposer is not None:
            proposer.reset()
            proposer.observe(obs, info)
        roller = BranchRoller(env, args.candidates, 16,
                              (lambda n: proposer.propose(n, gen)) if proposer is not None else None, kinds)
        rng = np.random.default_rng([seed, 3])
        try:
            for r in range(args.replans):
                acts, states, _, _ = roller.roll(r * args.execute, oracle, info, rng)
                cands = np.stack(acts)
                value = ValueFunction(model, obs, subgoal, 16)
                with torch.no_grad():
                    p = value.desired_probs(torch.from_numpy(cands)).numpy()  # (N, prefixes, questions)
                v = (p * subgoal.weights).sum(axis=(1, 2))
                d = pair_distance(np.stack([s["block_xy"] for s in states]), names, a, b)  # (N, 17)
                gains = d[:, 0] - d[:, -1]
                if gains.std() > 1e-6 and v.std() > 0:
                    corr.append(float(np.corrcoef(v, gains)[0, 1]))
                picked.append(float(gains[v.argmax()]))
                average.append(float(gains.mean()))
                beats.append(bool(gains[v.argmax()] > gains.mean() + 1e-9))
                for j, length in enumerate(value.prefixes):
                    labels["closer_p"] += list(p[:, j, closer_q])
                    labels["closer_y"] += list(d[:, 0] - d[:, length] > MOVE_DIST)
                    labels["touch_p"] += list(p[:, j, touch_q])
                    labels["touch_y"] += list(d[:, length] < TOUCH_DIST)
                done = False
                for k in range(args.execute):  # the trunk: the proposer's own next actions
                    act = cands[0][k] if proposer is not None else oracle.act(info)
                    obs, _, terminated, truncated, info = env.step(np.asarray(act, np.float32))
                    if proposer is not None:
                        proposer.observe(obs, info)
                    if terminated or truncated:
                        done = True
                        break
                if done:
                    break
        finally:
            roller.close()
            env.close()
    out = {"task": task, "proposer": args.proposer, "replans": len(picked), "candidates": args.candidates,
           "corr_value_true_gain": float(np.mean(corr)) if corr else None,
           "value_pick_beats_average": float(np.mean(beats)) if beats else None,
           "true_gain_of_value_pick_m": float(np.mean(picked)), "true_gain_of_average_m": float(np.mean(average)),
           "seconds": round(time.perf_counter() - t0, 1)}
    for q in ("closer", "touch"):
        pp, yy = np.asarray(labels[f"{q}_p"]), np.asarray(labels[f"{q}_y"], bool)
        out[f"{q}_yes_fraction"] = float(yy.mean())
        out[f"{q}_accuracy"] = float(np.mean((pp > 0.5) == yy))
        out[f"{q}_mean_p_when_yes"] = float(pp[yy].mean()) if yy.any() else None
        out[f"{q}_mean_p_when_no"] = float(pp[~yy].mean()) if (~yy).any() else None
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True)
    ap.add_argument("--tasks", default="paper", help="'paper' (the five push tasks) or a comma list of push_A_to_B")
    ap.add_argument("--proposer", choices=("policy", "oracle_noise"), default="policy")
    ap.add_argument("--policy", help="one base-policy run (with a single task)")
    ap.add_argument("--policy-root", help="folder of base-policy runs named after their tasks")
    ap.add_argument("--seeds", default="6000-6005")
    ap.add_argument("--ood", action="store_true")
    ap.add_argument("--candidates", type=int, default=8)
    ap.add_argument("--replans", type=int, default=4, help="replans per episode")
    ap.add_argument("--execute", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", help="also write the JSON report here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    tasks = PAPER_PUSH if args.tasks == "paper" else tuple(t.strip() for t in args.tasks.split(","))
    for t in tasks:
        if not t.startswith("push_") or "_to_" not in t or "_then_" in t:
            raise SystemExit(f"--tasks: {t!r} is not a single LangTable push task, push_A_to_B")
    if args.proposer == "policy" and not (args.policy or args.policy_root):
        raise SystemExit("--proposer policy needs --policy RUN (one task) or --policy-root DIR")
    if args.candidates < 2 or args.replans < 1 or args.execute < 1:
        raise SystemExit("--candidates must be >= 2, --replans and --execute >= 1")
    model = SemanticWorldModel.load(resolve_checkpoint(args.model))
    seeds = parse_seed_spec(args.seeds)
    per_task = [rank_task(model, t, seeds, args) for t in tasks]
    corrs = [r["corr_value_true_gain"] for r in per_task if r["corr_value_true_gain"] is not None]
    n = sum(r["replans"] for r in per_task)
    report = {"model": str(args.model), "seeds": args.seeds, "tasks": per_task,
              "mean_corr_value_true_gain": float(np.mean(corrs)) if corrs else None,
              "value_pick_beats_average": sum(r["value_pick_beats_average"] * r["replans"] for r in per_task) / n}
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
