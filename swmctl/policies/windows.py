"""Training data for the diffusion policy: episodes from trajectory stores, held in memory at the
encoder's resolution, and the episode-aware (observation, action-chunk) windows drawn from them.

A window at time ``t`` of an episode with T actions (T + 1 frames) pairs the observations
``t - obs_steps + 1 .. t`` with the actions ``t .. t + horizon - 1``. As in diffusion policy,
observations before the episode start repeat its first frame, and actions past its end repeat
its last action; a window never reads another episode. (Chi et al.'s chunk starts one step
earlier, at ``t - obs_steps + 1``; here ``actions[0]`` is the action to take *now*, so a planner
gets ``horizon`` actions that all lie in the future.)
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from swmctl.data.store import TrajectoryStore
from swmctl.errors import SwmctlError
from swmctl.utils.images import downsample
from swmctl.utils.memory import fix_mmap_threshold


def episode_windows(num_actions: int, obs_steps: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Local indices of every window of one episode: observations (T, obs_steps) into its T + 1
    frames and actions (T, horizon) into its T actions, padded by repetition at both edges."""
    t = np.arange(num_actions)[:, None]
    obs = np.clip(t + np.arange(-obs_steps + 1, 1)[None], 0, None)
    act = np.clip(t + np.arange(horizon)[None], None, num_actions - 1)
    return obs.astype(np.int64), act.astype(np.int64)


@dataclass(frozen=True)
class WindowIndex:
    """Global indices of all windows of several episodes laid end to end."""

    obs: np.ndarray  # (N, obs_steps) into the concatenated frames
    act: np.ndarray  # (N, horizon) into the concatenated actions
    episode: np.ndarray  # (N,) which episode each window comes from

    def __len__(self) -> int:
        return len(self.obs)


def build_windows(num_actions: Sequence[int], obs_steps: int, horizon: int) -> WindowIndex:
    """Windows of episodes with ``num_actions[i]`` actions each (and one more frame than actions),
    whose frames and actions are concatenated in this order."""
    obs, act, ep = [], [], []
    frame_off = act_off = 0
    for i, n in enumerate(num_actions):
        if n > 0:
            o, a = episode_windows(int(n), obs_steps, horizon)
            obs.append(o + frame_off)
            act.append(a + act_off)
            ep.append(np.full(int(n), i, np.int64))
        frame_off += int(n) + 1
        act_off += int(n)
    if not obs:
        return WindowIndex(np.zeros((0, obs_steps), np.int64), np.zeros((0, horizon), np.int64),
                           np.zeros(0, np.int64))
    return WindowIndex(np.concatenate(obs), np.concatenate(act), np.concatenate(ep))


def state_vectors(states: dict[str, np.ndarray], keys: Sequence[str]) -> np.ndarray:
    """Concatenate the named per-step state arrays into (T + 1, S) float32."""
    parts = []
    for k in keys:
        if k not in states:
            raise SwmctlError(f"episode has no state {k!r} (it has {', '.join(sorted(states))})")
        v = np.asarray(states[k], np.float32)
        parts.append(v.reshape(len(v), -1))
    if not parts:
        n = len(next(iter(states.values()))) if states else 0
        return np.zeros((n, 0), np.float32)
    return np.concatenate(parts, axis=1)


@dataclass(frozen=True)
class EpisodeKey:
    data_dir: str
    seed: int


def select_episodes(data_dirs: Sequence[str | os.PathLike], task: str) -> tuple[str, list[EpisodeKey]]:
    """The episodes of ``task`` (and, where the attribute exists, ``success`` true) in the stores;
    returns the world they come from and their keys, sorted by (folder, seed)."""
    if not data_dirs:
        raise SwmctlError("no data folder given: pass --data DATA_DIR (a folder made by 'swmctl collect')")
    keys: list[EpisodeKey] = []
    worlds: set[str] = set()
    seen_tasks: set[str] = set()
    for d in data_dirs:
        with TrajectoryStore(d) as store:
            for seed in store.seeds:
                attrs = json.loads(store.group(seed).attrs["meta_json"])
                seen_tasks.add(str(attrs.get("task")))
                if attrs.get("task") != task or not bool(attrs.get("success", True)):
                    continue
                worlds.add(str(attrs.get("env", store.manifest.get("env"))))
                keys.append(EpisodeKey(str(Path(d)), int(seed)))
    if not keys:
        tasks = ", ".join(sorted(t for t in seen_tasks if t != "None")) or "none"
        raise SwmctlError(f"no successful episodes of task {task!r} in {', '.join(map(str, data_dirs))} "
                          f"(tasks there: {tasks})")
    if len(worlds) != 1:
        raise SwmctlError(f"the episodes of {task!r} come from several worlds ({', '.join(sorted(worlds))}); "
                          "train one policy per world")
    return worlds.pop(), sorted(keys, key=lambda k: (k.data_dir, k.seed))


def split_episodes(keys: Sequence[EpisodeKey], val_episodes: int, seed: int) -> tuple[list[EpisodeKey], list[EpisodeKey]]:
    """A fixed held-out subset (at most 10% of the episodes, at least one) chosen by ``seed``."""
    if len(keys) < 2:
        raise SwmctlError(f"need at least 2 episodes (one is held out for validation), found {len(keys)}")
    n_val = max(1, min(int(val_episodes), len(keys) // 10))
    order = np.random.default_rng(seed).permutation(len(keys))
    val = sorted(order[:n_val].tolist())
    val_set = set(val)
    return [k for i, k in enumerate(keys) if i not in val_set], [keys[i] for i in val]


@dataclass
class PolicyData:
    """Frames (at the encoder's size), low-dim states and actions of some episodes, with windows."""

    frames: np.ndarray  # (F, h, w, 3) uint8
    states: np.ndarray  # (F, S) float32
    actions: np.ndarray  # (N, A) float32
    windows: WindowIndex
    keys: list[EpisodeKey]
    source_size: tuple[int, int]  # the camera frame size the episodes were recorded at
    aux: np.ndarray | None = None  # (F, D) float32 privileged auxiliary targets per frame, or None

    @property
    def num_steps(self) -> int:
        return int(len(self.actions))


def load_policy_data(keys: Sequence[EpisodeKey], image_size: tuple[int, int], state_keys: Sequence[str],
                     obs_steps: int, horizon: int,
                     on_episode: Callable[[int], Any] | None = None,
                     aux_keys: Sequence[str] = ()) -> PolicyData:
    """Read the episodes into memory, downsampling each frame once; ``aux_keys`` names the
    per-step states kept as auxiliary training targets (``PolicyData.aux``)."""
    fix_mmap_threshold()  # each episode's full-size frames are freed: keep them off the heap
    frames, states, actions, lengths, aux = [], [], [], [], []
    sizes: set[tuple[int, int]] = set()
    stores: dict[str, TrajectoryStore] = {}
    try:
        for i, k in enumerate(keys):
            store = stores.get(k.data_dir)
            if store is None:
                store = stores[k.data_dir] = TrajectoryStore(k.data_dir)
            ep = store.load(k.seed)
            sizes.add(tuple(ep.rgb.shape[1:3]))
            frames.append(downsample(ep.rgb, tuple(image_size), what="policy"))
            states.append(state_vectors(ep.states, state_keys))
            if aux_keys:
                aux.append(state_vectors(ep.states, aux_keys))
            actions.append(np.asarray(ep.actions, np.float32))
            lengths.append(ep.num_steps)
            if on_episode is not None:
                on_episode(i + 1)
    finally:
        for s in stores.values():
            s.close()
    dims = {a.shape[1] for a in actions}
    if len(dims) != 1:
        raise SwmctlError(f"episodes disagree on the action dimension: {sorted(dims)}")
    if len(sizes) != 1:
        raise SwmctlError(f"episodes were recorded at different frame sizes: {sorted(sizes)}")
    return PolicyData(np.concatenate(frames), np.concatenate(states), np.concatenate(actions),
                      build_windows(lengths, obs_steps, horizon), list(keys), sizes.pop(),
                      np.concatenate(aux) if aux_keys else None)


def resumed_split(split_file: Path, keys: Sequence[EpisodeKey]) -> tuple[list[EpisodeKey], list[EpisodeKey]]:
    """(training, held-out) episodes of a resumed run from its ``split.json``, matched by resolved
    folder and seed (the same folder named through a symlink or another working directory)."""
    try:
        split = json.loads(Path(split_file).read_text())
        val_set = {(os.path.realpath(d), int(s)) for d, s in split["val"]}
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise SwmctlError(f"cannot read {split_file}: {e}") from None
    held = [(os.path.realpath(k.data_dir), k.seed) in val_set for k in keys]
    train = [k for k, v in zip(keys, held) if not v]
    val = [k for k, v in zip(keys, held) if v]
    if not train or not val:
        raise SwmctlError(f"the data of {Path(split_file).parent.parent} changed: its held-out episodes are no longer there")
    return train, val
