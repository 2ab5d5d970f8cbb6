"""Scripted-oracle success rates on LangTable tasks (no rendering), with failing seeds.

    python benchmarks/langtable_oracle_success.py --seeds 0-49 reach_blue_cube separate_green_star ...
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swmctl.envs.langtable import LangTableEnv
from swmctl.envs.langtable.oracles import run_oracle
from swmctl.utils.seeds import format_seed_spec, parse_seed_spec

DEFAULT_TASKS = ["reach_blue_cube", "reach_red_moon", "separate_green_star", "separate_blue_cube",
                 "push_red_moon_to_blue_cube", "push_green_cube_to_blue_moon", "push_red_moon_to_green_star",
                 "push_red_pentagon_to_blue_moon", "push_yellow_pentagon_to_red_moon", "push_yellow_star_to_blue_cube",
                 "push_red_pentagon_to_blue_moon_then_yellow_pentagon_to_red_moon"]


def run(task: str, seeds: list[int], ood: bool = False) -> tuple[list[int], float]:
    env = LangTableEnv(task=task, ood=ood, render_mode=None)
    failures = []
    lengths = []
    for seed in seeds:
        success, steps, _ = run_oracle(env, seed)
        lengths.append(steps)
        if not success:
            failures.append(seed)
    env.close()
    return failures, float(np.mean(lengths))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("tasks", nargs="*", default=DEFAULT_TASKS)
    ap.add_argument("--seeds", default="0-49")
    ap.add_argument("--ood", action="store_true")
    args = ap.parse_args()
    seeds = parse_seed_spec(args.seeds)
    print(f"seeds {format_seed_spec(seeds)} ({len(seeds)}), block set {'ood' if args.ood else 'train'}")
    for task in args.tasks:
        t0 = time.perf_counter()
        fails, mean_len = run(task, seeds, args.ood)
        ok = len(seeds) - len(fails)
        print(f"{task:66s} {ok:3d}/{len(seeds)} = {100 * ok / len(seeds):5.1f}%  mean steps {mean_len:5.1f}  "
              f"failed seeds {fails or '-'}  ({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
