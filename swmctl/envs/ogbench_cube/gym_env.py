"""A gymnasium.Env over the swmctl cube world: 224x224 RGB observations, 5-D actions at 10 Hz.

    from swmctl.envs.ogbench_cube.gym_env import CubeWorldEnv
    env = CubeWorldEnv(task="stack_blue_yellow")
    frame, info = env.reset(seed=0)      # info["state"]: the privileged state (schema of predicates)
    frame, reward, terminated, truncated, info = env.step(env.action_space.sample())

reward is 1.0 on steps where the task succeeds (0.0 without a task); ``terminated`` is that
success when ``terminate_on_success``; ``truncated`` after ``max_steps`` actions. With
``env.render_frames = False`` a step returns None for the frame and skips the camera.

A stacking task also reports its two subgoals as the task spec has them (grasp the cube, put it
on the other): ``info["task"]`` names them and ``info["subgoal_index"]`` is the privileged
progress now (0; 1 while the cube is grasped; 2 on success), so that an evaluation can tell a
completion test's switch made while the cube was not held from one made on time.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from swmctl.envs.ogbench_cube.env import IMAGE_SIZE, make_cube_env
from swmctl.envs.ogbench_cube.tasks import Task, parse_task

MAX_STEPS = 200


class CubeWorldEnv(gym.Env):
    """OGBench's four-cube scene as swmctl collects it (frames rendered from the saved state)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str | None = None, ood: bool = False, max_steps: int = MAX_STEPS,
                 size: int = IMAGE_SIZE, fast_render: bool = True, terminate_on_success: bool = False,
                 render_mode: str | None = "rgb_array") -> None:
        from swmctl.envs.ogbench_cube.predicates import ContactModel
        from swmctl.envs.ogbench_cube.render import get_renderer

        self.task: Task | None = parse_task(task) if task else None
        self.max_steps = int(max_steps)
        self.terminate_on_success = bool(terminate_on_success)
        self.render_mode = render_mode
        self._sim = make_cube_env(ob_type="states", ood=False)
        self._sim.reset(seed=0)  # compile
        self._contacts = ContactModel(self._sim._model)
        self._renderer = get_renderer(ood=ood, fast=fast_render, size=size)
        self.observation_space = gym.spaces.Box(0, 255, (size, size, 3), np.uint8)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (5,), np.float32)
        self._frame: np.ndarray | None = None
        # False: step() skips the camera (most of a step's time) and returns None for the frame;
        # the evaluation runner turns it off for the steps whose frame no one reads
        self.render_frames = True
        self._reading: tuple[Any, dict[str, Any]] | None = None
        self._t = 0

    @property
    def sim(self) -> Any:
        """The wrapped OGBench state env (what OGBench's oracles and the branch roller drive)."""
        return self._sim

    @property
    def sim_reading(self) -> tuple[Any, dict[str, Any]]:
        """The wrapped env's ``(ob, info)`` after the last reset or step: what OGBench's oracles read."""
        if self._reading is None:
            raise RuntimeError("call reset() first")
        return self._reading

    def _observe(self, info: dict[str, Any], render: bool = True) -> tuple[np.ndarray | None, dict[str, Any], bool]:
        from swmctl.envs.ogbench_cube.predicates import task_success

        st = self._contacts.step_state(info["qpos"], info["qvel"])
        pads = st.pop("pad_touching")
        ok = self.task is not None and task_success(self.task, st["cube_pos"], st["cube_touching"], pads)
        self._frame = self._renderer.render(st["qpos"], st["qvel"]) if render else None
        info_out: dict[str, Any] = {"state": st, "success": bool(ok)}
        if self.task is not None and self.task.kind == "stack":
            info_out["task"] = {"name": self.task.name, "subgoals": [{"kind": "grasp"}, {"kind": "place"}]}
            info_out["subgoal_index"] = 2 if ok else int(bool(st["grasped"][self.task.cube]))
        return self._frame, info_out, bool(ok)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # The inner env is reseeded from ours, so reset(seed=s) always gives the same scene.
        ob, info = self._sim.reset(seed=int(self.np_random.integers(2**31)))
        self._reading = (ob, info)
        self._t = 0
        frame, out, _ = self._observe(info)
        return frame, out

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        ob, _, _, _, info = self._sim.step(a)
        self._reading = (ob, info)
        self._t += 1
        frame, out, ok = self._observe(info, render=self.render_frames)
        return frame, float(ok), bool(ok and self.terminate_on_success), self._t >= self.max_steps, out

    def render(self) -> np.ndarray | None:
        return None if self._frame is None else self._frame.copy()
