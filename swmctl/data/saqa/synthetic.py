"""Synthetic collections in the real store layout, for tests and benchmarks (no simulator).

The states follow the LangTable / OGBench schemas; the dynamics are a crude stand-in (a random
peg walk that drags blocks it touches), enough to make every family's answers vary. Frame ``t``
of every episode is filled with the value ``t % 256`` so readers can check which frame they got.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from swmctl.data.episode import Episode
from swmctl.data.store import STAGING, assemble_shard, new_manifest, save_manifest, write_episode_file

LT_TRAIN = ["red_moon", "red_pentagon", "blue_moon", "blue_cube", "green_cube", "green_star",
            "yellow_star", "yellow_pentagon"]
LT_OOD = ["red_cube", "red_star", "blue_star", "purple_pentagon", "green_moon", "green_pentagon",
          "yellow_moon", "purple_cube"]
OG_NAMES = ["red", "blue", "yellow", "green"]


def langtable_episode(seed: int, steps: int, ood: bool = False, image: int = 8, policy: str = "random") -> Episode:
    rng = np.random.default_rng(seed)
    n = steps + 1
    peg = np.zeros((n, 2))
    blocks = np.zeros((n, 8, 2))
    peg[0] = rng.uniform([0.23, -0.22], [0.52, 0.22])
    blocks[0] = rng.uniform([0.23, -0.22], [0.52, 0.22], size=(8, 2))
    actions = rng.uniform(-0.025, 0.025, size=(steps, 2))
    for t in range(steps):
        peg[t + 1] = np.clip(peg[t] + actions[t], [0.15, -0.3048], [0.60, 0.3048])
        b = blocks[t].copy()
        near = np.linalg.norm(b - peg[t + 1], axis=-1) < 0.04
        b[near] += peg[t + 1] - peg[t]  # blocks in contact are dragged along
        blocks[t + 1] = b
    rgb = np.broadcast_to((np.arange(n) % 256).astype(np.uint8)[:, None, None, None], (n, image, image, 3)).copy()
    attrs: dict[str, Any] = {"env": "langtable", "block_names": LT_OOD if ood else LT_TRAIN,
                             "block_set": "ood" if ood else "train", "ood": ood, "policy": policy,
                             "task": None, "success": False}
    yaw = rng.uniform(0, 2 * np.pi, size=(n, 8))
    return Episode(seed=seed, rgb=rgb, actions=actions.astype(np.float32),
                   states={"peg_xy": peg.astype(np.float32), "block_xy": blocks.astype(np.float32),
                           "block_yaw": yaw.astype(np.float32)}, attrs=attrs)


def ogbench_episode(seed: int, steps: int, ood: bool = False, image: int = 8) -> Episode:
    rng = np.random.default_rng(seed)
    n = steps + 1
    g = np.zeros((n, 3))
    g[0] = rng.uniform([0.3, -0.2, 0.05], [0.6, 0.2, 0.25])
    cubes = np.zeros((n, 4, 3))
    cubes[0, :, :2] = rng.uniform([0.3, -0.2], [0.6, 0.2], size=(4, 2))
    cubes[0, :, 2] = 0.02
    if rng.random() < 0.5:  # start with cube 0 stacked on cube 1
        cubes[0, 0] = cubes[0, 1] + [0.005, 0.0, 0.04]
    actions = rng.uniform(-1, 1, size=(steps, 5))
    grasped = np.zeros((n, 4), bool)
    for t in range(steps):
        g[t + 1] = np.clip(g[t] + 0.03 * actions[t, :3], [0.25, -0.3, 0.02], [0.65, 0.3, 0.3])
        c = cubes[t].copy()
        hold = np.linalg.norm(c - g[t], axis=-1) < 0.03
        grasped[t] = hold
        c[hold] += g[t + 1] - g[t]
        cubes[t + 1] = c
    grasped[-1] = np.linalg.norm(cubes[-1] - g[-1], axis=-1) < 0.03
    d = np.linalg.norm(cubes[:, :, None] - cubes[:, None], axis=-1)
    touch = (d < 0.045) & ~np.eye(4, dtype=bool)[None]
    gt = np.linalg.norm(cubes - g[:, None], axis=-1) < 0.04
    rgb = np.broadcast_to((np.arange(n) % 256).astype(np.uint8)[:, None, None, None], (n, image, image, 3)).copy()
    attrs = {"env": "ogbench", "cube_names": OG_NAMES, "background": "ood" if ood else "default", "ood": ood,
             "policy": "random", "task": None, "success": False}
    return Episode(seed=seed, rgb=rgb, actions=actions.astype(np.float32),
                   states={"gripper_pos": g.astype(np.float32), "gripper_opening": np.zeros(n, np.float32),
                           "cube_pos": cubes.astype(np.float32), "cube_yaw": np.zeros((n, 4), np.float32),
                           "grasped": grasped, "gripper_touching": gt | grasped, "cube_touching": touch},
                   attrs=attrs)


def write_collection(root: str | Path, env: str, seeds: list[int], steps: int = 30, ood: bool = False,
                     episodes_per_shard: int = 50, image: int = 8) -> Path:
    """Write a synthetic collection folder readable by :class:`~swmctl.data.store.TrajectoryStore`."""
    root = Path(root)
    (root / STAGING).mkdir(parents=True, exist_ok=True)
    cfg = {"env": env, "policy": "random", "task": None, "ood": ood, "noise_scale": None, "random_prob": None,
           "max_steps": steps, "extra": {"synthetic": True}}
    manifest = new_manifest(cfg)
    make = langtable_episode if env == "langtable" else ogbench_episode
    files = []
    for s in seeds:
        p = root / STAGING / f"ep_{s:07d}.hdf5"
        write_episode_file(p, make(s, steps, ood=ood, image=image))
        files.append(p)
    for k in range(0, len(files), episodes_per_shard):
        name = f"shard_{len(manifest['shards']):05d}.hdf5"
        part = files[k:k + episodes_per_shard]
        packed = assemble_shard(root / name, part, {"env_name": env})
        manifest["shards"].append({"file": name, "seeds": [s for s, _ in packed]})
        for (s, key) in packed:
            manifest["episodes"][str(s)] = {"file": name, "demo": key, "num_steps": steps, "success": False}
        for p in part:
            p.unlink()
    save_manifest(root, manifest)
    return root
