"""Scripted LangTable policies: oracles for every task, and suboptimal data policies.

The push oracle pushes in straight lines: it picks the side of the destination block whose
straight path is freest of other blocks, walks the peg around the block to a point behind it on
the push line, pushes, and re-approaches when the block drifts off the line. Policies read the
privileged state from ``info`` (as returned by :class:`LangTableEnv`).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from swmctl.envs.langtable import scene as S
from swmctl.envs.langtable.blocks import block_radius
from swmctl.envs.langtable.env import ACTION_LIMIT
from swmctl.envs.langtable.tasks import SEPARATE_DIST, Subgoal, subgoal_done

RANDOM_LIMIT = 0.025  # the paper's fork: suboptimal actions uniform in [-0.025, 0.025]
PUSH_CONTACT_GAP = 0.012  # peg surface to block surface when lining up behind a block
PUSH_GOAL_DIST = 0.05  # push the block until it is this far (centre to centre) from the destination
ALIGN_TOL = 0.012  # lateral offset from the push line that triggers a re-approach
BEHIND_TOL = 0.012
CLEARANCE = 0.02  # extra margin when walking the peg around a block


class Policy(Protocol):
    def reset(self, info: dict[str, Any], rng: np.random.Generator) -> None: ...
    def act(self, info: dict[str, Any]) -> np.ndarray: ...


def _limit(delta: np.ndarray, speed: float = ACTION_LIMIT) -> np.ndarray:
    """Scale a displacement so that no axis exceeds ``speed`` (keeps its direction)."""
    m = np.max(np.abs(delta))
    return (delta if m <= speed else delta * (speed / m)).astype(np.float32)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.array([1.0, 0.0])


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from point ``p`` to segment ``ab``."""
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


_LO = np.array([S.X_MIN + 0.02, S.Y_MIN + 0.02])
_HI = np.array([S.X_MAX - 0.02, S.Y_MAX - 0.02])


def _around(peg: np.ndarray, centre: np.ndarray, goal: np.ndarray, radius: float) -> np.ndarray:
    """A waypoint on a circle around ``centre`` that walks the peg from its side towards ``goal``."""
    rel = peg - centre
    ang_p = np.arctan2(rel[1], rel[0])
    rg = goal - centre
    ang_g = np.arctan2(rg[1], rg[0])
    diff = (ang_g - ang_p + np.pi) % (2 * np.pi) - np.pi
    step = np.sign(diff) * min(abs(diff), 0.9)
    wp = centre + radius * np.array([np.cos(ang_p + step), np.sin(ang_p + step)])
    return np.clip(wp, _LO, _HI)


class RandomPolicy:
    """Each action uniform in [-limit, limit] per axis."""

    def __init__(self, limit: float = RANDOM_LIMIT):
        self.limit = limit
        self.rng = np.random.default_rng(0)

    def reset(self, info: dict[str, Any], rng: np.random.Generator) -> None:
        self.rng = rng

    def act(self, info: dict[str, Any]) -> np.ndarray:
        return self.rng.uniform(-self.limit, self.limit, 2).astype(np.float32)


class PushController:
    """Push one block to a goal point in straight lines, re-approaching when it drifts."""

    def __init__(self, block: int, radius: float):
        self.block = block
        self.reach = radius + S.PEG_RADIUS + PUSH_CONTACT_GAP  # peg centre to block centre behind it
        self.pushing = False

    def act(self, peg: np.ndarray, blocks: np.ndarray, goal: np.ndarray) -> np.ndarray:
        a = blocks[self.block]
        to_goal = goal - a
        dist = np.linalg.norm(to_goal)
        d = _unit(to_goal)
        behind = a - d * self.reach
        rel = peg - a
        along = np.dot(rel, d)  # negative when the peg is behind the block
        lateral = abs(rel[0] * d[1] - rel[1] * d[0])
        if self.pushing and (lateral > ALIGN_TOL * 1.5 or along > -0.5 * self.reach):
            self.pushing = False  # the block slid off the line: go back behind it
        if not self.pushing and lateral < ALIGN_TOL and abs(along + self.reach) < BEHIND_TOL:
            self.pushing = True
        if self.pushing:
            # Drive through the block centre along the push line, slowing near the goal.
            speed = float(np.clip(dist, 0.008, ACTION_LIMIT))
            aim = a + d * 0.02 - peg
            correction = (a - d * self.reach) - peg
            correction -= np.dot(correction, d) * d  # keep only the lateral part
            return _limit(_unit(aim) * speed + correction, ACTION_LIMIT)
        return _limit(self._approach(peg, blocks, a, behind) - peg)

    def _approach(self, peg: np.ndarray, blocks: np.ndarray, a: np.ndarray, behind: np.ndarray) -> np.ndarray:
        """Next waypoint towards ``behind`` that walks around the block instead of through it."""
        keep_out = self.reach - 0.004
        if _seg_dist(a, peg, behind) >= keep_out:
            return behind
        return _around(peg, a, behind, self.reach + CLEARANCE)


def choose_push_goal(a: int, b: int, blocks: np.ndarray, radius_b: float) -> np.ndarray:
    """Offset of the goal from block ``b``: the side whose straight path from ``a`` is freest."""
    best, best_cost = None, np.inf
    src, dst = blocks[a], blocks[b]
    for ang in np.linspace(0, 2 * np.pi, 16, endpoint=False):
        off = PUSH_GOAL_DIST * np.array([np.cos(ang), np.sin(ang)])
        goal = dst + off
        d = _unit(goal - src)
        behind = src - d * (radius_b + S.PEG_RADIUS + PUSH_CONTACT_GAP + 0.01)
        cost = np.linalg.norm(goal - src)
        if np.any(behind < _LO) or np.any(behind > _HI):
            cost += 1.0  # the peg cannot get behind the block
        for k in range(len(blocks)):
            if k in (a,):
                continue
            clear = _seg_dist(blocks[k], src, goal)
            need = 0.05 if k != b else 0.045
            if clear < need:
                cost += 0.5 + (need - clear) * 10
        if cost < best_cost:
            best, best_cost = off, cost
    return best


class SubgoalOracle:
    """Scripted controller for one subgoal (reach, push or separate)."""

    def __init__(self, g: Subgoal, names: list[str]):
        self.g = g
        self.idx = {n: i for i, n in enumerate(names)}
        self.names = names
        self.pusher = PushController(self.idx[g.block], block_radius(g.block))
        self.goal_offset: np.ndarray | None = None
        self.separate_goal: np.ndarray | None = None

    def act(self, info: dict[str, Any]) -> np.ndarray:
        peg = np.asarray(info["peg_xy"], np.float64)
        blocks = np.asarray(info["block_xy"], np.float64)
        a = self.idx[self.g.block]
        if self.g.kind == "reach":
            return self._reach(peg, blocks, a)
        if self.g.kind == "push":
            b = self.idx[self.g.other]
            if self.goal_offset is None or not self.pusher.pushing:
                self.goal_offset = choose_push_goal(a, b, blocks, block_radius(self.g.block))
            return self.pusher.act(peg, blocks, blocks[b] + self.goal_offset)
        if self.g.kind == "separate":
            if self.separate_goal is None or not self.pusher.pushing:
                self.separate_goal = self._separate_goal(blocks)
            return self.pusher.act(peg, blocks, self.separate_goal)
        raise ValueError(self.g.kind)

    def _reach(self, peg: np.ndarray, blocks: np.ndarray, a: int) -> np.ndarray:
        """Go to the block, around any other block on the way, slowing down to touch it gently."""
        target = blocks[a]
        dist = np.linalg.norm(target - peg)
        for k in np.argsort(np.linalg.norm(blocks - peg, axis=1)):
            if k == a:
                continue
            keep_out = block_radius(self.names[k]) + S.PEG_RADIUS + 0.008
            if _seg_dist(blocks[k], peg, target) < keep_out and np.linalg.norm(blocks[k] - peg) < dist:
                return _limit(_around(peg, blocks[k], target, keep_out + CLEARANCE) - peg)
        speed = float(np.clip(dist - 0.03, 0.006, ACTION_LIMIT))
        return _limit(_unit(target - peg) * speed, speed)

    def _separate_goal(self, blocks: np.ndarray) -> np.ndarray:
        """Where to push the centre block so every avoid block ends up out of range."""
        c = blocks[self.idx[self.g.block]]
        avoid = [blocks[self.idx[n]] for n in self.g.avoid]
        others = [blocks[i] for n, i in self.idx.items() if n != self.g.block]
        best, best_score = c, -np.inf
        for ang in np.linspace(0, 2 * np.pi, 24, endpoint=False):
            d = np.array([np.cos(ang), np.sin(ang)])
            goal = c + d * (SEPARATE_DIST + 0.06)
            if np.any(goal < _LO + 0.03) or np.any(goal > _HI - 0.03):
                continue
            score = min(np.linalg.norm(goal - p) for p in avoid)
            # avoid paths through other blocks and goals next to them
            score -= sum(0.1 for p in others if _seg_dist(p, c + d * 0.03, goal) < 0.05)
            behind = c - d * self.pusher.reach
            score -= sum(0.05 for p in avoid if np.linalg.norm(p - behind) < 0.03)
            if score > best_score:
                best, best_score = goal, score
        return best


class TaskOracle:
    """The expert: one scripted controller per subgoal, switching as the env reports progress."""

    def __init__(self) -> None:
        self.controllers: list[SubgoalOracle] = []

    def reset(self, info: dict[str, Any], rng: np.random.Generator) -> None:
        task = info["task"]
        if task is None:
            raise ValueError("the expert needs a task")
        self.controllers = [SubgoalOracle(Subgoal(g["kind"], g["block"], g["other"], tuple(g["avoid"])),
                                          info["block_names"]) for g in task["subgoals"]]

    def act(self, info: dict[str, Any]) -> np.ndarray:
        i = min(int(info["subgoal_index"]), len(self.controllers) - 1)
        return self.controllers[i].act(info)


class NoisyPolicy:
    """An expert with Gaussian action noise and, with probability ``random_prob``, a random action."""

    def __init__(self, expert: Policy, noise_scale: float, random_prob: float, limit: float = RANDOM_LIMIT):
        self.expert, self.noise_scale, self.random_prob, self.limit = expert, noise_scale, random_prob, limit
        self.rng = np.random.default_rng(0)

    def reset(self, info: dict[str, Any], rng: np.random.Generator) -> None:
        self.rng = rng
        self.expert.reset(info, rng)

    def act(self, info: dict[str, Any]) -> np.ndarray:
        a = self.expert.act(info)
        if self.rng.random() < self.random_prob:
            return self.rng.uniform(-self.limit, self.limit, 2).astype(np.float32)
        noisy = a + self.rng.normal(0.0, self.noise_scale, 2)
        return np.clip(noisy, -ACTION_LIMIT, ACTION_LIMIT).astype(np.float32)


class PlayPolicy:
    """Scripted play: chains random reach and push subgoals for the whole episode.

    Expert-quality motion that covers the board, for world-model data (episodes do not stop at
    a success). A subgoal is dropped for a new one when it is achieved or after ``patience`` steps.
    """

    def __init__(self, push_prob: float = 0.7, patience: int = 40):
        self.push_prob, self.patience = push_prob, patience
        self.rng = np.random.default_rng(0)
        self.current: SubgoalOracle | None = None
        self.age = 0

    def reset(self, info: dict[str, Any], rng: np.random.Generator) -> None:
        self.rng = rng
        self.current = None

    def _new_subgoal(self, names: list[str]) -> SubgoalOracle:
        a, b = self.rng.choice(len(names), size=2, replace=False)
        if self.rng.random() < self.push_prob:
            g = Subgoal("push", names[a], other=names[b])
        else:
            g = Subgoal("reach", names[a])
        self.age = 0
        return SubgoalOracle(g, names)

    def act(self, info: dict[str, Any]) -> np.ndarray:
        names = list(info["block_names"])
        if self.current is not None:
            done = subgoal_done(self.current.g, tuple(names), np.asarray(info["peg_xy"]), np.asarray(info["block_xy"]))
            if done or self.age >= self.patience:
                self.current = None
        if self.current is None:
            self.current = self._new_subgoal(names)
        self.age += 1
        return self.current.act(info)


def run_oracle(env: Any, seed: int) -> tuple[bool, int, dict[str, Any]]:
    """Run the task oracle in ``env`` from ``reset(seed=seed)`` to the end of the episode.

    Returns (success, steps taken, the info of the reset).
    """
    _, start_info = env.reset(seed=seed)
    policy = TaskOracle()
    policy.reset(start_info, np.random.default_rng(seed))
    info, steps = start_info, 0
    while steps < env.max_steps:
        _, _, terminated, truncated, info = env.step(policy.act(info))
        steps += 1
        if terminated or truncated:
            break
    return bool(info["success"]), steps, start_info
