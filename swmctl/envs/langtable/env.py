"""``LangTableEnv``: a gymnasium Env over the pybullet LangTable scene."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from swmctl.envs.langtable import blocks as B
from swmctl.envs.langtable import scene as S
from swmctl.envs.langtable.tasks import DEFAULT_AVOID, Task, TaskProgress, block_set_for, parse_task

ACTION_LIMIT = 0.03  # metres per control step, per axis (the paper's action space)
EPISODE_STEPS = 120
MIN_BLOCK_SEP = 0.055  # centre distance between blocks at reset (above the 0.05 "touching" test)
MIN_PEG_SEP = 0.06
TOUCH_RANGE = (0.045, 0.055)  # separate tasks: avoid blocks start touching the centre block
PUSH_MIN_START = 0.12
REACH_MIN_START = 0.10
SEPARATE_CLEAR = 0.14  # other blocks start this far from the centre block of a separate task


class LangTableEnv(gym.Env):
    """Push blocks on a table with a peg: 10 Hz, xy-delta actions, 180x320 RGB observations.

    ``info`` carries the privileged state after every reset/step: ``peg_xy`` (2,),
    ``block_xy`` (8, 2), ``block_yaw`` (8,), ``block_names``, ``block_set``, the task, its
    progress (``subgoal_index``; ``subgoal_to_go``, metres from the current subgoal's success
    test) and ``success``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str | None = None, ood: bool = False, max_steps: int = EPISODE_STEPS,
                 terminate_on_success: bool = True, render_mode: str | None = "rgb_array",
                 image_size: tuple[int, int] = (S.IMAGE_H, S.IMAGE_W)):
        self.base_task: Task | None = parse_task(task) if task else None
        self.block_set = block_set_for(self.base_task, ood)
        self.block_names = B.BLOCK_SETS[self.block_set]
        self.max_steps = int(max_steps)
        self.terminate_on_success = terminate_on_success
        self.render_mode = render_mode
        # False: step() skips the camera and returns None for the frame (physics and info as
        # always); the evaluation runner turns it off for the steps whose frame no one reads
        self.render_frames = True
        self.scene = S.Scene(image_size)
        h, w = image_size
        self.observation_space = gym.spaces.Box(0, 255, (h, w, 3), np.uint8)
        self.action_space = gym.spaces.Box(-ACTION_LIMIT, ACTION_LIMIT, (2,), np.float32)
        self.task: Task | None = None
        self.progress: TaskProgress | None = None
        self._frame: np.ndarray | None = None
        self._steps = 0

    # -- gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        xy, yaw, peg, task = sample_layout(self.np_random, self.block_names, self.base_task)
        self.task = task
        self.progress = TaskProgress(task) if task else None
        self.scene.build(self.block_names, xy, yaw, peg)
        self._steps = 0
        self._frame = self.scene.render()
        info = self._info()
        if self.progress is not None:
            info["success"] = self._update_progress(0, info)
        return self._frame, info

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"LangTable actions are (dx, dy); got shape {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a}")
        self.scene.step(np.clip(a, -ACTION_LIMIT, ACTION_LIMIT))
        self._steps += 1
        self._frame = self.scene.render() if self.render_mode and self.render_frames else None
        info = self._info()
        success = False
        if self.progress is not None:
            success = self._update_progress(self._steps, info)
        info["success"] = success
        terminated = bool(success and self.terminate_on_success)
        truncated = self._steps >= self.max_steps
        if not self.render_frames:
            return None, float(success), terminated, truncated, info
        obs = self._frame if self._frame is not None else np.zeros(self.observation_space.shape, np.uint8)
        return obs, float(success), terminated, truncated, info

    def render(self):
        return None if self._frame is None else self._frame.copy()

    def close(self) -> None:
        self.scene.close()

    def _update_progress(self, step: int, info: dict[str, Any]) -> bool:
        """Advance the task's progress on ``info``'s state and write it into ``info`` (the subgoal
        index and distance to go *after* this step); returns whether the task is done."""
        assert self.progress is not None
        done = self.progress.update(step, self.block_names, info["peg_xy"], info["block_xy"])
        info["subgoal_index"] = self.progress.index
        info["subgoal_to_go"] = self.progress.to_go(self.block_names, info["peg_xy"], info["block_xy"])
        return done

    # -- privileged state -------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        return scene_state(self.scene)

    def _info(self) -> dict[str, Any]:
        st = self.state()
        info: dict[str, Any] = dict(st)
        info["block_names"] = list(self.block_names)
        info["block_set"] = self.block_set
        info["task"] = self.task.to_dict() if self.task else None
        info["subgoal_index"] = self.progress.index if self.progress else 0
        info["step"] = self._steps
        info["success"] = False
        return info


def scene_state(scene: S.Scene) -> dict[str, np.ndarray]:
    """The privileged state of a scene: peg xy, block xy and yaw."""
    xy, yaw, _ = scene.block_poses()
    return {"peg_xy": scene.peg_xy(), "block_xy": xy, "block_yaw": yaw}


def _spawn_bounds() -> tuple[np.ndarray, np.ndarray]:
    lo = np.array([S.X_MIN + S.SPAWN_MARGIN, S.Y_MIN + S.SPAWN_MARGIN])
    hi = np.array([S.X_MAX - S.SPAWN_MARGIN, S.Y_MAX - S.SPAWN_MARGIN])
    return lo, hi


def sample_layout(rng: np.random.Generator, names: tuple[str, ...], task: Task | None,
                  max_tries: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray, Task | None]:
    """Random block poses and peg position for a task (rejection sampling, seeded by ``rng``)."""
    lo, hi = _spawn_bounds()
    idx = {n: i for i, n in enumerate(names)}
    for _ in range(max_tries):
        resolved = task
        xy = np.full((len(names), 2), np.nan)
        fixed: set[int] = set()  # blocks placed by the task's constraints
        pairs_ok: set[frozenset[int]] = set()  # pairs allowed to start touching
        clear_of: dict[int, float] = {}
        if task is not None and task.subgoals[0].kind == "separate":
            g = task.subgoals[0]
            centre = idx[g.block]
            avoid = g.avoid
            if task.random_avoid:
                others = [n for n in names if n != g.block]
                avoid = tuple(rng.choice(others, size=DEFAULT_AVOID, replace=False).tolist())
                resolved = task.with_avoid(avoid)
            xy[centre] = rng.uniform(lo + 0.05, hi - 0.05)
            fixed.add(centre)
            angle0 = rng.uniform(0, 2 * np.pi)
            for k, name in enumerate(avoid):
                ang = angle0 + k * 2 * np.pi / max(len(avoid), 3) + rng.uniform(-0.3, 0.3)
                r = rng.uniform(*TOUCH_RANGE)
                xy[idx[name]] = xy[centre] + r * np.array([np.cos(ang), np.sin(ang)])
                fixed.add(idx[name])
                pairs_ok.add(frozenset((centre, idx[name])))
            for a in avoid:
                for b in avoid:
                    if a < b:
                        pairs_ok.add(frozenset((idx[a], idx[b])))
            clear_of = {centre: SEPARATE_CLEAR}
        ok = True
        for i in range(len(names)):
            if i in fixed:
                continue
            for _ in range(max_tries):
                p = rng.uniform(lo, hi)
                placed = ~np.isnan(xy[:, 0])
                d = np.linalg.norm(xy[placed] - p, axis=1) if placed.any() else np.array([np.inf])
                far = all(np.linalg.norm(xy[c] - p) > r for c, r in clear_of.items())
                if d.min() > MIN_BLOCK_SEP and far:
                    xy[i] = p
                    break
            else:
                ok = False
                break
        if not ok:
            continue
        if any(np.linalg.norm(xy[i] - xy[j]) <= MIN_BLOCK_SEP for i in range(len(names)) for j in range(i)
               if frozenset((i, j)) not in pairs_ok):
            continue
        if resolved is not None and not _task_start_ok(resolved, idx, xy):
            continue
        for _ in range(max_tries):
            peg = rng.uniform(lo, hi)
            if np.linalg.norm(xy - peg, axis=1).min() > MIN_PEG_SEP and (
                    resolved is None or resolved.subgoals[0].kind != "reach"
                    or np.linalg.norm(xy[idx[resolved.subgoals[0].block]] - peg) > REACH_MIN_START):
                break
        else:
            continue
        yaw = rng.uniform(0, 2 * np.pi, len(names))
        return xy, yaw, peg, resolved
    raise RuntimeError("could not sample a LangTable layout; the constraints are too tight")


def _task_start_ok(task: Task, idx: dict[str, int], xy: np.ndarray) -> bool:
    """No subgoal may hold at reset (a task that starts solved teaches nothing)."""
    for g in task.subgoals:
        if g.kind == "push" and np.linalg.norm(xy[idx[g.block]] - xy[idx[g.other]]) < PUSH_MIN_START:
            return False
    return True
