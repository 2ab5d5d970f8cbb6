"""AVD training pairs: (frame t, actions t..t+chunk-1, frame t+chunk) from every episode of the
collections (any policy, any task), with frames held in memory at the model's resolution."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from swmctl.data.store import TrajectoryStore
from swmctl.errors import SwmctlError
from swmctl.model.batching import resize_frames
from swmctl.policies.windows import EpisodeKey
from swmctl.utils.memory import fix_mmap_threshold


def all_episodes(data_dirs: Sequence[str]) -> tuple[str, list[EpisodeKey]]:
    """The world and every episode of the stores, sorted by (folder, seed)."""
    keys: list[EpisodeKey] = []
    worlds: set[str] = set()
    for d in data_dirs:
        with TrajectoryStore(d) as store:
            for seed in store.seeds:
                attrs = json.loads(store.group(seed).attrs["meta_json"])
                worlds.add(str(attrs.get("env", store.manifest.get("env"))))
                keys.append(EpisodeKey(str(d), int(seed)))
    if not keys:
        raise SwmctlError(f"no episodes in {', '.join(data_dirs)}")
    if len(worlds) != 1:
        raise SwmctlError(f"the collections mix worlds ({', '.join(sorted(worlds))}); train one AVD model per world")
    return worlds.pop(), sorted(keys, key=lambda k: (k.data_dir, k.seed))


def pair_starts(num_actions: int, chunk: int) -> np.ndarray:
    """Steps t whose whole chunk lies inside an episode of ``num_actions`` actions."""
    return np.arange(max(0, num_actions - chunk + 1))


@dataclass
class PairData:
    frames: np.ndarray  # (F, h, w, 3) uint8, episodes end to end
    actions: np.ndarray  # (N, A) float32, episodes end to end
    context: np.ndarray  # (P,) frame index of each pair's current frame
    first_action: np.ndarray  # (P,) index of its first action
    chunk: int
    source_size: tuple[int, int]

    def __len__(self) -> int:
        return len(self.context)

    def chunks(self, idx: np.ndarray) -> np.ndarray:
        return self.actions[self.first_action[idx, None] + np.arange(self.chunk)[None]]

    def targets(self, idx: np.ndarray) -> np.ndarray:
        return self.frames[self.context[idx] + self.chunk]


def load_pairs(keys: Sequence[EpisodeKey], image_size: tuple[int, int], chunk: int) -> PairData:
    fix_mmap_threshold()  # each episode's full-size frames are freed: keep them off the heap
    frames, actions, ctx, first = [], [], [], []
    sizes: set[tuple[int, int]] = set()
    f_off = a_off = 0
    stores: dict[str, TrajectoryStore] = {}
    try:
        for k in keys:
            store = stores.get(k.data_dir) or stores.setdefault(k.data_dir, TrajectoryStore(k.data_dir))
            ep = store.load(k.seed, with_branches=False)
            sizes.add(tuple(ep.rgb.shape[1:3]))
            frames.append(resize_frames(ep.rgb, image_size))
            actions.append(np.asarray(ep.actions, np.float32))
            t = pair_starts(ep.num_steps, chunk)
            ctx.append(f_off + t)
            first.append(a_off + t)
            f_off += ep.num_steps + 1
            a_off += ep.num_steps
    finally:
        for s in stores.values():
            s.close()
    if len(sizes) != 1:
        raise SwmctlError(f"episodes were recorded at different frame sizes: {sorted(sizes)}")
    return PairData(np.concatenate(frames), np.concatenate(actions), np.concatenate(ctx).astype(np.int64),
                    np.concatenate(first).astype(np.int64), chunk, sizes.pop())
