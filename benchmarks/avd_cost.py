"""What an AVD plan costs, per network size and DDIM step count, measured side by side.

An AVD plan (MPPI, 10 iterations x 16 samples, plus the initial proposals) predicts 16 frames 11
times; each prediction is ``num_inference_steps`` U-Net passes, then the world model reads the 16
predicted frames. This times one such iteration (predict 16 frames, upsample, score them with the
world model) for each AVD variant, on untrained models of the given sizes (the compute of a
trained one), one thread, in one process, alternating the variants so that a busy machine slows
them alike. It prints seconds per iteration and per plan, and the ratio to the first variant:
what a 50-seed closed-loop AVD cell would take at each setting.

    python benchmarks/avd_cost.py --world langtable --variants "32,32,64:4" "16,16,32:4" "16,16,32:2"
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any, Sequence

from swmctl.errors import SwmctlError

ITERATIONS_PER_PLAN = 11  # the proposals' iteration + MPPI's 10
SAMPLES = 16


def parse_variant(text: str) -> tuple[tuple[int, ...], int]:
    """'32,32,64:4' -> ((32, 32, 64), 4): U-Net channels per level and DDIM steps."""
    try:
        channels, steps = text.split(":")
        return tuple(int(c) for c in channels.split(",")), int(steps)
    except ValueError:
        raise SwmctlError(f"bad variant {text!r}: use CHANNELS:STEPS, e.g. 32,32,64:4") from None


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", default="langtable", choices=("langtable", "ogbench"))
    ap.add_argument("--task", default=None, help="task whose questions the world model answers "
                    "(default: push_red_moon_to_blue_cube / stack_blue_yellow)")
    ap.add_argument("--model", default=None, help="world-model run folder (default: the shipped one of the world)")
    ap.add_argument("--variants", nargs="+", default=["32,32,64:4", "16,16,32:4", "32,32,64:2", "16,16,32:2"])
    ap.add_argument("--repeats", type=int, default=3, help="timed iterations per variant (the median is kept)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        import numpy as np
        import torch

        from swmctl.model.commands import resolve_checkpoint
        from swmctl.model.swm import SemanticWorldModel
        from swmctl.planning.bench import default_avd, frame_of
        from swmctl.planning.spec import load_task_spec
        from swmctl.pretrained import default_world_model

        if args.repeats < 1:
            raise SwmctlError("--repeats must be >= 1")
        torch.set_num_threads(1)
        task = args.task or {"langtable": "push_red_moon_to_blue_cube", "ogbench": "stack_blue_yellow"}[args.world]
        model = SemanticWorldModel.load(resolve_checkpoint(args.model or default_world_model(args.world)))
        model.network.eval()
        questions = load_task_spec(args.world, task).subgoals[-1].questions
        frame = frame_of(args.world, task)
        variants = [parse_variant(v) for v in args.variants]
        avds = [default_avd(args.world, 16, channels=c, num_inference_steps=s) for c, s in variants]
        actions = torch.zeros(SAMPLES, 16, len(model.action_stats.low))

        def iteration(avd: Any) -> float:
            t0 = time.perf_counter()
            with torch.no_grad():
                frames = avd.predict(frame, actions, torch.Generator().manual_seed(0), camera_size=True)
                model.frames_logodds(frames, questions)
            return time.perf_counter() - t0

        for avd in avds:
            iteration(avd)  # warm-up
        times: list[list[float]] = [[] for _ in avds]
        for _ in range(args.repeats):  # alternate, so load on the machine hits every variant alike
            for i, avd in enumerate(avds):
                times[i].append(iteration(avd))
        rows = []
        for (channels, steps), avd, ts in zip(variants, avds, times):
            it = float(np.median(ts))
            rows.append({"channels": list(channels), "ddim_steps": steps, "parameters": avd.num_parameters(),
                         "s_per_iteration": round(it, 4), "s_per_plan": round(it * ITERATIONS_PER_PLAN, 3)})
        base = rows[0]["s_per_plan"]
        for r in rows:
            r["ratio_to_first"] = round(r["s_per_plan"] / base, 3)
        if args.json:
            print(json.dumps({"world": args.world, "task": task, "rows": rows}))
            return 0
        print(f"AVD plan cost ({args.world}, {task}; {SAMPLES} candidates x {ITERATIONS_PER_PLAN} iterations, one thread)")
        print("channels      DDIM  params     s/iteration  s/plan  ratio")
        for r in rows:
            print(f"{','.join(map(str, r['channels'])):12s}  {r['ddim_steps']:4d}  {r['parameters']:9,d}  "
                  f"{r['s_per_iteration']:11.3f}  {r['s_per_plan']:6.2f}  {r['ratio_to_first']:5.2f}")
    except SwmctlError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
