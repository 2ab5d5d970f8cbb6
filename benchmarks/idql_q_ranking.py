"""Does IDQL's critic rank successful episodes above failed ones, on episodes it never saw?

For every episode of held-out collections (e.g. noisy-expert episodes of the task on unseen
seeds, about half of them successful), the trained critic scores the recorded chunks:
min(Q1, Q2) of the target critic at steps 0, H, 2H, ... (H = the agent's chunk length) with the
recorded actions. Reported:

- ``auc_first``: P(Q of a successful episode's first chunk > Q of a failed one's) (ties half);
- ``auc_mean``: the same with each episode's mean Q over its first ``--chunks`` chunks;
- ``auc_step``: at each of those steps, the same over the episodes still running, averaged;
- the mean Q of successful and failed episodes' first chunks.

A critic that ignores what happens scores 0.5.

    python benchmarks/idql_q_ranking.py --idql runs/idql --data data/lt_noisy_heldout --json
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def rank_auc(pos: np.ndarray, neg: np.ndarray) -> float | None:
    """P(a positive scores above a negative), ties counted half; None without both kinds (the
    world model's ranking AUC, :func:`swmctl.model.metrics.group_auc`, over one group)."""
    from swmctl.model.metrics import group_auc

    pos, neg = np.asarray(pos, np.float64), np.asarray(neg, np.float64)
    auc, pairs = group_auc(np.concatenate([pos, neg]), np.r_[np.ones(len(pos), bool), np.zeros(len(neg), bool)],
                           np.zeros(len(pos) + len(neg), np.int64))
    return auc if pairs else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--idql", required=True, help="IDQL run or checkpoint folder")
    ap.add_argument("--data", required=True, action="append", help="held-out collection folder(s)")
    ap.add_argument("--chunks", type=int, default=3, help="chunks per episode averaged for auc_mean")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import torch

    from swmctl.data.store import TrajectoryStore
    from swmctl.errors import SwmctlError
    from swmctl.policies.idql import IDQLPolicy
    from swmctl.policies.proposer import resolve_policy_checkpoint

    try:
        agent = IDQLPolicy.load(resolve_policy_checkpoint(args.idql))
        stores = [TrajectoryStore(d) for d in args.data]
    except SwmctlError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    h = agent.config.policy.horizon
    keys = agent.config.policy.state_keys
    t0 = time.perf_counter()
    first: dict[bool, list[float]] = {True: [], False: []}
    mean: dict[bool, list[float]] = {True: [], False: []}
    per_step: list[dict[bool, list[float]]] = [{True: [], False: []} for _ in range(args.chunks)]
    with torch.no_grad():
        for store in stores:
            for seed in store.seeds:
                ep = store.load(seed, with_branches=False)
                ok = bool(ep.attrs.get("success", store.refs[seed].success))
                qs = []
                for k in range(args.chunks):
                    t = k * h
                    if t + h > len(ep.actions):
                        break
                    state = {key: ep.states[key][t] for key in keys} if keys else None
                    q = float(agent.chunk_q(ep.rgb[t], state, ep.actions[t:t + h][None])[0])
                    qs.append(q)
                    per_step[k][ok].append(q)
                if qs:
                    first[ok].append(qs[0])
                    mean[ok].append(float(np.mean(qs)))
    for s in stores:
        s.close()
    steps = [rank_auc(np.array(d[True]), np.array(d[False])) for d in per_step]
    out = {"episodes": {"successful": len(first[True]), "failed": len(first[False])}, "chunk": h,
           "auc_first": rank_auc(np.array(first[True]), np.array(first[False])),
           "auc_mean": rank_auc(np.array(mean[True]), np.array(mean[False])),
           "auc_step": float(np.mean([a for a in steps if a is not None])) if any(a is not None for a in steps) else None,
           "auc_per_step": steps,
           "q_first_successful": float(np.mean(first[True])) if first[True] else None,
           "q_first_failed": float(np.mean(first[False])) if first[False] else None,
           "wall_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    e = out["episodes"]
    print(f"{e['successful']} successful and {e['failed']} failed held-out episodes, chunks of {h}")

    def fmt(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.3f}"

    print(f"ranking AUC: first chunk {fmt(out['auc_first'])}, mean of {args.chunks} chunks {fmt(out['auc_mean'])}, "
          f"per step {fmt(out['auc_step'])}")
    print(f"mean Q of the first chunk: successful {fmt(out['q_first_successful'])}, failed {fmt(out['q_first_failed'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
