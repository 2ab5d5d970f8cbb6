"""IDQL's offline data: every episode of a world's collections (any policy, any task), labelled
with the binary success reward of one task from privileged state, as chunk-level transitions.

A transition at step t of an episode with T actions is (s_t, a_{t:t+H}, r, s_{t'}) with
t' = min(t + H, T). With k the first step whose state satisfies the task (-1: never):
r = done = 1 when t < k <= t + H (the chunk reaches success), r = done = 0 when the chunk ends
before k, and windows with t >= k are dropped (the task is over there: the evaluation env stops
at success). A chunk that runs past the end of an unsuccessful episode bootstraps from V(s_T):
the episode was cut by its time limit, which is not a terminal state.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from swmctl.data.store import TrajectoryStore
from swmctl.errors import SwmctlError
from swmctl.policies.windows import EpisodeKey, PolicyData


def langtable_success_step(task_name: str, states: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> int | None:
    """First state index at which the LangTable task holds (-1: never); None when it cannot be
    told (the task's blocks are not in the episode's block set, or a ``separate_<block>`` task
    whose avoid blocks were drawn for another episode's task)."""
    from swmctl.envs.langtable.tasks import TaskProgress, parse_task

    task = parse_task(task_name)
    if task.random_avoid:
        spec = attrs.get("task_spec") if attrs.get("task") == task_name else None
        avoid = tuple((spec or {}).get("subgoals", [{}])[0].get("avoid") or ())
        if not avoid:
            return None
        task = task.with_avoid(avoid)
    if "block_names" not in attrs or "peg_xy" not in states or "block_xy" not in states:
        raise SwmctlError("a LangTable episode without block_names / peg_xy / block_xy cannot be labelled")
    names = tuple(attrs["block_names"])
    if not task.blocks <= set(names):  # another block set (e.g. the OOD one): the task is not in this scene
        return None
    progress = TaskProgress(task)
    for t in range(len(states["peg_xy"])):
        if progress.update(t, names, states["peg_xy"][t], states["block_xy"][t]):
            return t
    return -1


def ogbench_success_step(task_name: str, states: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> int:
    """First state index at which the OGBench task holds (-1: never): the stored ``success_step``
    of an episode collected for this task, else recomputed from the stored contacts. The pads'
    own contacts are not stored; ``gripper_touching`` (any gripper geom) stands for them, which
    is stricter for "released" in stacking and looser for reaching."""
    from swmctl.envs.ogbench_cube.predicates import success_per_step
    from swmctl.envs.ogbench_cube.tasks import parse_task

    task = parse_task(task_name)
    if attrs.get("task") == task.name and "success_step" in attrs:
        return int(attrs["success_step"])
    ok = success_per_step(task, dict(states), np.asarray(states["gripper_touching"]))
    return int(np.argmax(ok)) if ok.any() else -1


def success_step(world: str, task: str, states: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> int | None:
    if world == "langtable":
        return langtable_success_step(task, states, attrs)
    if world == "ogbench":
        return ogbench_success_step(task, states, attrs)
    raise SwmctlError(f"no IDQL reward labelling for env {world!r}")


def world_episodes(data_dirs: Sequence[str], task: str) -> tuple[str, list[EpisodeKey], list[int]]:
    """Every episode of the stores, with its success step for ``task``; episodes that cannot be
    labelled (see :func:`langtable_success_step`) are left out. Returns (world, keys, steps)."""
    if not data_dirs:
        raise SwmctlError("no data folder given: pass --data DATA_DIR (a folder made by 'swmctl collect')")
    found: list[tuple[EpisodeKey, int]] = []
    worlds: set[str] = set()
    for d in data_dirs:
        with TrajectoryStore(d) as store:
            for seed in store.seeds:
                attrs = json.loads(store.group(seed).attrs["meta_json"])
                world = str(attrs.get("env", store.manifest.get("env")))
                worlds.add(world)
                if len(worlds) > 1:
                    raise SwmctlError(f"the collections mix worlds ({', '.join(sorted(worlds))}); train one agent per world")
                ep = store.load(seed, with_rgb=False, with_branches=False)
                k = success_step(world, task, ep.states, attrs)
                if k is not None:
                    found.append((EpisodeKey(d, int(seed)), k))
    if not found:
        raise SwmctlError(f"no episode in {', '.join(data_dirs)} can be labelled for task {task!r}")
    found.sort(key=lambda x: (x[0].data_dir, x[0].seed))
    return worlds.pop(), [k for k, _ in found], [s for _, s in found]


def chunk_labels(num_actions: int, success_at: int, horizon: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per step t of one episode: (kept (T,) bool, reward (T,), done (T,), next state offset (T,) = t' - t)."""
    t = np.arange(num_actions)
    nxt = np.minimum(t + horizon, num_actions) - t
    if success_at < 0:
        zeros = np.zeros(num_actions, np.float32)
        return np.ones(num_actions, bool), zeros, zeros.copy(), nxt
    kept = t < success_at
    reached = ((t < success_at) & (success_at <= t + horizon)).astype(np.float32)
    return kept, reached, reached.copy(), nxt


@dataclass(frozen=True)
class Transitions:
    """Critic transitions over the windows of a :class:`PolicyData` (same order, kept ones only)."""

    window: np.ndarray  # (N,) index into data.windows
    frame: np.ndarray  # (N,) global frame index of s_t
    next_frame: np.ndarray  # (N,) global frame index of s_t'
    reward: np.ndarray  # (N,) float32
    done: np.ndarray  # (N,) float32

    def __len__(self) -> int:
        return len(self.window)


def build_transitions(data: PolicyData, success_steps: Sequence[int], horizon: int) -> Transitions:
    """Label every window of ``data`` (whose episodes are ``data.keys`` with these success steps)."""
    if len(success_steps) != len(data.keys):
        raise SwmctlError(f"{len(success_steps)} success steps for {len(data.keys)} episodes")
    win, rew, done, nxt = [], [], [], []
    start = 0
    for i, k in enumerate(success_steps):
        n = int((data.windows.episode == i).sum())
        kept, r, d, off = chunk_labels(n, int(k), horizon)
        idx = start + np.nonzero(kept)[0]
        win.append(idx)
        rew.append(r[kept])
        done.append(d[kept])
        nxt.append(off[kept])
        start += n
    window = np.concatenate(win).astype(np.int64)
    frame = data.windows.obs[window, -1]
    return Transitions(window, frame, frame + np.concatenate(nxt).astype(np.int64),
                       np.concatenate(rew).astype(np.float32), np.concatenate(done).astype(np.float32))
