"""Scoring time of the world model: N candidate action sequences against one image.

    python benchmarks/bench_swm_scoring.py --model runs/lt_main [--candidates 64 --actions 16]

Prints the parameter count and the median time of one batched ``score`` call (image encoded
once, every candidate x prefix x question in one forward pass) without and with the gradient
w.r.t. the actions.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from swmctl.model.commands import resolve_checkpoint
from swmctl.model.swm import SemanticWorldModel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--model", required=True)
    ap.add_argument("--candidates", type=int, default=64)
    ap.add_argument("--actions", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    m = SemanticWorldModel.load(resolve_checkpoint(args.model))
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (*m.source_image_size, 3), dtype=np.uint8)
    lo, hi = np.array(m.action_stats.low), np.array(m.action_stats.high)
    cand = torch.from_numpy(rng.uniform(lo, hi, (args.candidates, args.actions, m.action_stats.dim)).astype(np.float32))
    questions = ["Is the robotic peg touching the red moon?", "Is the robotic peg closer to the red moon?"]
    prefixes = [args.actions // 2, args.actions]
    n_params = sum(p.numel() for p in m.network.parameters())
    print(f"model {args.model}: {n_params / 1e6:.2f} M parameters; torch threads {torch.get_num_threads()}")

    def timed(grad: bool) -> float:
        times = []
        for _ in range(args.repeats):
            c = cand.clone().requires_grad_(grad)
            t0 = time.perf_counter()
            if grad:
                m.score(image, c, questions, prefixes).sum().backward()
            else:
                with torch.no_grad():
                    m.score(image, c, questions, prefixes)
            times.append(time.perf_counter() - t0)
        return statistics.median(times[1:])  # the first call warms up

    n = args.candidates * len(prefixes) * len(questions)
    no_grad, with_grad = timed(False), timed(True)
    print(f"{args.candidates} candidates x {args.actions} actions x {len(prefixes)} prefixes x {len(questions)} "
          f"questions = {n} answers per call")
    print(f"score without gradient: {1000 * no_grad:.1f} ms (median of {args.repeats - 1})")
    print(f"score with gradient w.r.t. actions: {1000 * with_grad:.1f} ms ({with_grad / no_grad:.2f}x)")


if __name__ == "__main__":
    main()
