"""Collection speed of the OGBench cube world with and without swmctl's speed-ups, side by side.

    flock /tmp/swmctl-bench.lock python benchmarks/bench_ogbench_collect.py --episodes 2 --steps 50

Modes (all 224x224, 10 Hz, the same seeds and policy):
  inline       OGBench's visual env, rendering every step while it simulates (default visuals:
               shadows, translucent arm meshes): no speed-ups
  replay_full  simulate in the state env, render afterwards from saved qpos/qvel, default visuals
  replay       the same with shadows off, the arm-link meshes hidden and no MSAA (swmctl's default)

Each mode runs one warm-up episode first (env creation and GL context are per-process costs,
paid once per collect worker). Frames per second = frames / episode wall time, one process;
``LP_NUM_THREADS`` defaults to 1 like the collect workers, so ``--workers 2`` doubles it.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("LP_NUM_THREADS", "1")  # before MuJoCo / llvmpipe load


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--policy", default="noisy")
    ap.add_argument("--task", default="stack_blue_yellow")
    ap.add_argument("--modes", default="inline,replay_full,replay")
    args = ap.parse_args()

    from swmctl.envs import CollectConfig, get_world

    world = get_world("ogbench")
    print(f"OGBench cube collection: {args.episodes} episodes x {args.steps} steps per mode, "
          f"policy={args.policy} task={args.task}, LP_NUM_THREADS={os.environ['LP_NUM_THREADS']}, "
          f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '<unset>')}")
    rows = []
    for mode in args.modes.split(","):
        cfg = world.check_config(CollectConfig(env="ogbench", policy=args.policy, task=args.task,
                                               max_steps=args.steps, extra={"render": mode}))
        t = time.perf_counter()
        world.collect_episode(CollectConfig(**{**cfg.to_dict(), "max_steps": 1}), 10_000)  # warm-up
        setup = time.perf_counter() - t
        frames = total = render = physics = 0.0
        for seed in range(args.episodes):
            ep, tm = world.collect_episode(cfg, seed)
            frames += len(ep.rgb)
            total += tm.total
            render += tm.render
            physics += tm.physics
        rows.append((mode, frames / total, 1000 * render / frames, 1000 * physics / args.steps / args.episodes,
                     1000 * (total - render - physics) / frames, setup))
        print(f"  {mode:12s} {frames / total:6.2f} frames/s   render {1000 * render / frames:6.1f} ms/frame   "
              f"physics+policy {rows[-1][3]:5.2f} ms/step   labels+other {rows[-1][4]:5.2f} ms/frame   "
              f"(setup {setup:.1f} s)", flush=True)
    base = {m: fps for m, fps, *_ in rows}
    if "inline" in base and "replay" in base:
        print(f"speed-up replay vs inline: x{base['replay'] / base['inline']:.2f}")
    if "replay_full" in base and "replay" in base:
        print(f"speed-up replay vs replay_full: x{base['replay'] / base['replay_full']:.2f}")
    if "replay" in base:
        eps = 300 * 201 / base["replay"] / 2 / 60
        print(f"=> 300 episodes x 200 steps with --workers 2 (if the 2 cores scale linearly): ~{eps:.0f} min")


if __name__ == "__main__":
    main()
