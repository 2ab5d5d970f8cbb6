"""Training throughput of the base diffusion policy (windows/s) and its sampling latency.

    python benchmarks/bench_policy_train.py --data data/lt_expert --task push_red_moon_to_blue_cube \
        --minutes 1.5 [--threads 1] [--config cfg.yaml]

Trains a fresh policy for a short wall-clock budget into a temporary folder, then times
``sample`` for a few candidate counts. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import torch

from swmctl.data.store import TrajectoryStore
from swmctl.policies import DiffusionPolicy, PolicyTrainConfig, train_policy


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True, nargs="+")
    ap.add_argument("--task", required=True)
    ap.add_argument("--minutes", type=float, default=1.5)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--config", default=None)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = PolicyTrainConfig.from_yaml(args.config)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        s = train_policy(args.data, args.task, f"{tmp}/run", cfg, max_minutes=args.minutes, progress=False)
        wall = time.perf_counter() - t0
        policy = DiffusionPolicy.load(f"{tmp}/run/last")
    with TrajectoryStore(args.data[0]) as store:
        ep = store.load(store.seeds[0])
    obs_state = {k: ep.states[k][:2] for k in policy.config.state_keys} or None
    latency = {}
    for n in (1, 16, 64):
        policy.sample(ep.rgb[:2], obs_state, n=n, generator=torch.Generator().manual_seed(0))
        t = time.perf_counter()
        for _ in range(3):
            policy.sample(ep.rgb[:2], obs_state, n=n, generator=torch.Generator().manual_seed(0))
        latency[f"sample_n{n}_ms"] = round((time.perf_counter() - t) / 3 * 1000, 1)
    print(json.dumps({"threads": torch.get_num_threads(), "steps": s["step"], "train_windows_per_s": round(s["samples_per_s"], 1),
                      "noise_samples_per_s": round(s["samples_per_s"] * cfg.noise_samples, 1),
                      "batch_size": cfg.batch_size, "noise_samples": cfg.noise_samples, "parameters": s["parameters"],
                      "episodes": s["episodes"], "windows": s["windows"], "epochs": round(s["step"] * cfg.batch_size / s["windows"], 2),
                      "train_loss": s["train_loss"], "val_loss": s["val_loss"], "wall_s_incl_loading": round(wall, 1),
                      **latency}))


if __name__ == "__main__":
    main()
