"""Action sources for the cube world, built on OGBench's scripted oracles.

- expert: ``CubeMarkovOracle`` (closed loop) driven towards the task. For ``stack_A_B`` the
  oracle's target is overwritten every step with A and pos(B) + 4 cm, yaw(B) (OGBench's own
  stacking target). For ``reach_A`` it runs the oracle's approach phases with the gripper open,
  then closes the gripper until a pad touches A, then opens it and lifts away.
- noisy: the same, plus OGBench's "noisy" dataset noise: per episode xi ~ U(0, noise_scale),
  Gaussian noise of std (xi, xi, xi, 3 xi, 10 xi), and a uniform random action with
  probability ``random_prob``.
- play: ``CubePlanOracle`` (open-loop keyframes with smoothed noise) that picks a new random
  target whenever its plan ends (OGBench's "play" data). Task-free.
- random: uniform actions in [-1, 1]^5.
- grasp (counterfactual branches only, :mod:`branches`): the Markov oracle picking a cube up.

All randomness comes from the global ``np.random`` (OGBench's oracles use it), which the caller
seeds per episode.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swmctl.envs.ogbench_cube.tasks import Task

STACK_OFFSET = np.array([0.0, 0.0, 0.04])
DEFAULT_NOISE_SCALE = 0.1  # OGBench noisy datasets: xi ~ U(0, 0.1)
DEFAULT_RANDOM_PROB = 0.1


class Policy:
    """Maps (ob, info) to an action; ``reset`` is called once after env.reset."""

    def reset(self, env: Any, ob: Any, info: dict[str, Any]) -> None:  # pragma: no cover - interface
        pass

    def act(self, env: Any, ob: Any, info: dict[str, Any]) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError


class RandomPolicy(Policy):
    def act(self, env: Any, ob: Any, info: dict[str, Any]) -> np.ndarray:
        return np.random.uniform(-1.0, 1.0, size=5)


def _task_info(info: dict[str, Any], task: Task) -> dict[str, Any]:
    """``info`` with the oracle's target fields set for ``task``."""
    info = dict(info)
    info["privileged/target_block"] = task.cube
    if task.kind == "stack":
        info["privileged/target_block_pos"] = info[f"privileged/block_{task.base}_pos"] + STACK_OFFSET
        info["privileged/target_block_yaw"] = info[f"privileged/block_{task.base}_yaw"]
    else:
        # Never "placed": the approach/grasp phases are all the reach expert uses.
        info["privileged/target_block_pos"] = np.array([10.0, 10.0, 10.0])
        info["privileged/target_block_yaw"] = np.zeros(1)
    return info


class MarkovPolicy(Policy):
    """OGBench's Markov oracle aimed at the target that :meth:`target_info` writes into ``info``."""

    def __init__(self) -> None:
        self.oracle: Any = None

    def target_info(self, info: dict[str, Any]) -> dict[str, Any]:  # pragma: no cover - interface
        raise NotImplementedError

    def reset(self, env: Any, ob: Any, info: dict[str, Any]) -> None:
        from ogbench.manipspace.oracles.markov.cube_markov import CubeMarkovOracle

        self.oracle = CubeMarkovOracle(env=env, min_norm=0.4)
        self.oracle.reset(ob, self.target_info(info))

    def act(self, env: Any, ob: Any, info: dict[str, Any]) -> np.ndarray:
        action = np.asarray(self.oracle.select_action(ob, self.target_info(info)), dtype=np.float64)
        return np.clip(action, -1.0, 1.0)


class ExpertPolicy(MarkovPolicy):
    """OGBench's Markov oracle aimed at ``task`` (see module docstring)."""

    def __init__(self, task: Task) -> None:
        super().__init__()
        self.task = task
        self.touched = False

    def target_info(self, info: dict[str, Any]) -> dict[str, Any]:
        return _task_info(info, self.task)

    def reset(self, env: Any, ob: Any, info: dict[str, Any]) -> None:
        super().reset(env, ob, info)
        self.touched = False

    def act(self, env: Any, ob: Any, info: dict[str, Any]) -> np.ndarray:
        action = super().act(env, ob, info)
        if self.task.kind == "reach":
            action = self._reach(self.target_info(info), action)
        return action

    def _reach(self, info: dict[str, Any], action: np.ndarray) -> np.ndarray:
        # The Markov oracle's phase 3 closes the gripper on the cube; the reach expert lets it
        # close until the pads touch (gripper_contact rises), then opens and lifts away.
        if info["proprio/gripper_contact"][0] > 0.1:
            self.touched = True
        if self.touched:
            eff = info["proprio/effector_pos"]
            target = info[f"privileged/block_{self.task.cube}_pos"] + np.array([0.0, 0.0, 0.15])
            out = np.zeros(5)
            out[:3] = np.clip((target - eff) * 10.0, -1.0, 1.0)
            out[4] = -1.0
            return out
        return action


class GraspPolicy(MarkovPolicy):
    """Pick ``cube`` up and lift it ``LIFT`` m above ``start`` (its position when the policy began).

    A subgoal for counterfactual branches: the Markov oracle's approach / grasp phases, then its
    "move to the target" phase straight up (the target is above the cube, so no carry phase).
    """

    LIFT = 0.12

    def __init__(self, cube: int, start: np.ndarray) -> None:
        super().__init__()
        self.cube = int(cube)
        self.target = np.asarray(start, np.float64) + np.array([0.0, 0.0, self.LIFT])

    def target_info(self, info: dict[str, Any]) -> dict[str, Any]:
        info = dict(info)
        info["privileged/target_block"] = self.cube
        info["privileged/target_block_pos"] = self.target
        info["privileged/target_block_yaw"] = info[f"privileged/block_{self.cube}_yaw"]
        return info


class NoisyPolicy(Policy):
    """A base policy plus OGBench's per-episode Gaussian noise and random actions."""

    def __init__(self, base: Policy, noise_scale: float, random_prob: float) -> None:
        self.base = base
        self.noise_scale = float(noise_scale)
        self.random_prob = float(random_prob)
        self.xi = 0.0

    def reset(self, env: Any, ob: Any, info: dict[str, Any]) -> None:
        self.base.reset(env, ob, info)
        self.xi = float(np.random.uniform(0.0, self.noise_scale)) if self.noise_scale > 0 else 0.0

    def act(self, env: Any, ob: Any, info: dict[str, Any]) -> np.ndarray:
        action = self.base.act(env, ob, info)
        # Draw both every step so the random stream does not depend on the branch taken.
        u = np.random.uniform()
        noise = np.random.normal(0.0, 1.0, size=5) * self.xi * np.array([1.0, 1.0, 1.0, 3.0, 10.0])
        if u < self.random_prob:
            return np.random.uniform(-1.0, 1.0, size=5)
        return np.clip(action + noise, -1.0, 1.0)


class PlayPolicy(Policy):
    """OGBench's plan oracle, re-targeted (``env.set_new_target``) whenever a plan finishes."""

    def __init__(self, noise: float = 0.1, noise_smoothing: float = 0.5) -> None:
        self.noise = noise
        self.noise_smoothing = noise_smoothing
        self.oracle: Any = None

    def reset(self, env: Any, ob: Any, info: dict[str, Any]) -> None:
        from ogbench.manipspace.oracles.plan.cube_plan import CubePlanOracle

        self.oracle = CubePlanOracle(env=env, noise=self.noise, noise_smoothing=self.noise_smoothing)
        self.oracle.reset(ob, info)

    def act(self, env: Any, ob: Any, info: dict[str, Any]) -> np.ndarray:
        if self.oracle.done:
            ob, info = env.set_new_target()
            self.oracle.reset(ob, info)
        return np.clip(np.asarray(self.oracle.select_action(ob, info), dtype=np.float64), -1.0, 1.0)


def make_policy(name: str, task: Task | None, noise_scale: float | None, random_prob: float | None) -> Policy:
    """Policy object for a (checked) config; ``name`` is never "mix" here (resolved per seed)."""
    if name == "random":
        return RandomPolicy()
    if name == "play":
        return PlayPolicy()
    assert task is not None, "expert/noisy need a task (checked by WORLD.check_config)"
    if name == "expert":
        return ExpertPolicy(task)
    if name == "noisy":
        return NoisyPolicy(ExpertPolicy(task), noise_scale if noise_scale is not None else DEFAULT_NOISE_SCALE,
                           random_prob if random_prob is not None else DEFAULT_RANDOM_PROB)
    raise ValueError(f"unknown policy {name!r}")
