"""Does the world model rank a base policy's proposals the way the simulator does?

Gradient planning and best-of-N selection only help if the planning value V orders candidate
action chunks like their true outcomes. This benchmark measures that on the states the base
policy itself visits (LangTable push tasks):

1. roll the base policy out from each seed, replanning every ``--execute`` actions;
2. at every replan, sample ``--candidates`` chunks, score them with V (the task spec's value) and
   replay each one in the simulator (the env is deterministic: reset with the seed, replay the
   executed prefix, then the chunk), recording how much closer it brings the two blocks;
3. report the correlation between V and that true gain, the true gain of V's favourite vs the
   average candidate, and the accuracy of the "closer together" answer against its labels.

    python benchmarks/value_ranking.py --model runs/lt --policy runs/improve/policies/TASK \\
        --task push_green_cube_to_blue_moon --seeds 6000-6005
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from swmctl.data.saqa.families_langtable import MOVE_DIST  # the "closer together" threshold
from swmctl.evaluation.envs import make_eval_env
from swmctl.model.commands import resolve_checkpoint
from swmctl.model.swm import SemanticWorldModel
from swmctl.planning.spec import load_task_spec
from swmctl.planning.value import ValueFunction
from swmctl.policies.diffusion import ClosedLoopPolicy, DiffusionPolicy
from swmctl.policies.proposer import resolve_policy_checkpoint
from swmctl.utils.seeds import parse_seed_spec

def pair_distance(info: dict, a: str, b: str) -> float:
    names, xy = list(info["block_names"]), np.asarray(info["block_xy"])
    return float(np.linalg.norm(xy[names.index(a)] - xy[names.index(b)]))


def replay(task: str, ood: bool, seed: int, actions: list[np.ndarray]) -> tuple[list[np.ndarray], list[dict]]:
    """Frames and infos of the episode ``seed`` driven by ``actions`` from its reset."""
    env = make_eval_env("langtable", task, ood)
    try:
        obs, info = env.reset(seed=seed)
        frames, infos = [obs], [info]
        for a in actions:
            obs, _, _, _, info = env.step(np.asarray(a, np.float32))
            frames.append(obs)
            infos.append(info)
    finally:
        env.close()
    return frames, infos


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True)
    ap.add_argument("--policy", required=True)
    ap.add_argument("--task", required=True, help="a LangTable push task, push_A_to_B")
    ap.add_argument("--seeds", default="6000-6005")
    ap.add_argument("--ood", action="store_true")
    ap.add_argument("--candidates", type=int, default=8)
    ap.add_argument("--replans", type=int, default=4, help="replans per episode")
    ap.add_argument("--execute", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if not args.task.startswith("push_") or "_to_" not in args.task or "_then_" in args.task:
        raise SystemExit("--task must be a single LangTable push task, push_A_to_B")
    a, b = args.task[len("push_"):].split("_to_")
    model = SemanticWorldModel.load(resolve_checkpoint(args.model))
    policy = DiffusionPolicy.load(resolve_policy_checkpoint(args.policy))
    subgoal = load_task_spec("langtable", args.task).subgoals[0]
    closer_q = next(i for i, q in enumerate(subgoal.questions) if "closer" in q)
    gen = torch.Generator().manual_seed(0)
    corr, picked, average, p_closer, label = [], [], [], [], []
    for seed in parse_seed_spec(args.seeds):
        executed: list[np.ndarray] = []
        frames, infos = replay(args.task, args.ood, seed, [])
        loop = ClosedLoopPolicy(policy)
        loop.reset(frames[0], infos[0])
        for _ in range(args.replans):
            cands = loop.propose(n=args.candidates, generator=gen)
            value = ValueFunction(model, frames[-1], subgoal, cands.shape[1])
            with torch.no_grad():
                p = value.desired_probs(torch.from_numpy(cands)).numpy()  # (N, prefixes, questions)
            v = (p * subgoal.weights).sum(axis=(1, 2))  # V, from the same single model call
            d0 = pair_distance(infos[-1], a, b)
            gains = []
            for c in range(len(cands)):
                rollout, outcome = replay(args.task, args.ood, seed, executed + list(cands[c]))
                if c == 0:  # the base policy executes candidate 0: its replay holds the next state
                    step_to = len(executed) + args.execute + 1
                    next_frames, next_infos = rollout[:step_to], outcome[:step_to]
                d = [pair_distance(i, a, b) for i in outcome[len(executed):]]
                gains.append(d0 - d[-1])
                for j, length in enumerate(value.prefixes):
                    p_closer.append(p[c, j, closer_q])
                    label.append(d0 - d[min(length, len(d) - 1)] > MOVE_DIST)
            gains_arr = np.asarray(gains)
            if gains_arr.std() > 1e-6 and v.std() > 0:
                corr.append(float(np.corrcoef(v, gains_arr)[0, 1]))
            picked.append(float(gains_arr[v.argmax()]))
            average.append(float(gains_arr.mean()))
            executed += list(cands[0][: args.execute])  # the base policy's own next actions
            frames, infos = next_frames, next_infos
            for f, i in zip(frames[-args.execute:], infos[-args.execute:]):
                loop.observe(f, i)
            if infos[-1]["success"]:
                break
    pc, lab = np.asarray(p_closer), np.asarray(label, bool)
    report = {
        "task": args.task, "replans": len(picked), "candidates": args.candidates,
        "corr_value_true_gain": float(np.mean(corr)) if corr else None,
        "true_gain_of_value_pick_m": float(np.mean(picked)), "true_gain_of_average_m": float(np.mean(average)),
        "closer_yes_fraction": float(lab.mean()),
        "closer_accuracy": float(np.mean((pc > 0.5) == lab)),
        "closer_mean_p_when_yes": float(pc[lab].mean()) if lab.any() else None,
        "closer_mean_p_when_no": float(pc[~lab].mean()) if (~lab).any() else None,
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
