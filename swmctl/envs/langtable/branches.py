"""Counterfactual branches for LangTable: alternative action chunks from one trunk state.

At a branch point the pybullet state is saved; each branch runs ``horizon`` actions with
physics only (the trunk frame at the branch point is the branch's image), its privileged states
are recorded, and the state is restored, so the trunk goes on exactly as without branches.

The chunks span what a planner compares from one start:

- ``oracle``: the expert's own continuation (the trunk's expert; a task or random-subgoal oracle
  for trunks without one), run closed loop on the branch;
- ``oracle_noise``: the same closed-loop expert with Gaussian action noise (std log-uniform in
  [0.002, 0.02]): the fine spread of a policy's samples;
- ``oracle_rotated``: the oracle branch's chunk rotated by 20-180 degrees, open loop;
- ``other_push`` / ``other_reach``: the oracle of another subgoal (push another block to another
  block, or this block elsewhere; reach some block);
- ``sweep``: a straight line towards a random block (+-30 degrees) at a random speed;
- ``random``: uniform random actions in [-0.025, 0.025] (the paper's suboptimal data);
- ``policy``: samples of a base policy (given by the collect runner as a proposer);
- ``push_away``: the oracle pushing the block of the trunk's current push subgoal *away* from its
  partner (a random pair for trunks without one): contact with the named block in the wrong
  direction, the counter-example to "the pushed block ends up closer" that expert data lacks
  (with oracle_noise's noise, so that several of one point differ).
  Not in the default mix; ask for it with ``swmctl collect --branch-kinds``.
"""

from __future__ import annotations

import copy
import os
import tempfile
from typing import Any, Callable

import numpy as np

from swmctl.data.episode import BranchSet
from swmctl.envs.langtable import scene as S
from swmctl.envs.langtable.env import ACTION_LIMIT, LangTableEnv, scene_state
from swmctl.envs.langtable.oracles import RANDOM_LIMIT, NoisyPolicy, PlayPolicy, SubgoalOracle, TaskOracle
from swmctl.envs.langtable.tasks import Subgoal

# Stored as indices into this tuple (with the names), so new kinds are appended, never inserted.
KINDS = ("oracle", "oracle_noise", "oracle_rotated", "other_push", "other_reach", "sweep", "random", "policy",
         "push_away")
# The order branch kinds are assigned in (cycled for K beyond its length); "oracle" comes first
# because "oracle_rotated" replays its chunk.
_MIX = ("oracle", "oracle_noise", "other_push", "sweep", "oracle_noise", "oracle_rotated", "random",
        "other_push", "oracle_noise", "other_reach", "sweep", "oracle_rotated")
NOISE_RANGE = (0.002, 0.02)

# A policy proposer: ``propose(n) -> (n, >= horizon, 2)`` chunks for the current trunk state.
ProposeFn = Callable[[int], np.ndarray]


def branch_plan(k: int, with_policy: bool) -> list[str]:
    """The kinds of ``k`` branches at one point: half base-policy samples when a policy is given."""
    n_policy = (k + 1) // 2 if with_policy else 0
    rest = k - n_policy
    kinds = ["policy"] * n_policy + [_MIX[i % len(_MIX)] for i in range(rest)]
    if "oracle_rotated" in kinds and "oracle" not in kinds:
        kinds[kinds.index("oracle_rotated")] = "oracle"
    return kinds


def current_push(info: dict[str, Any]) -> tuple[str, str] | None:
    """(block, partner) of the trunk task's current subgoal when it is a push, else None."""
    task = info.get("task")
    subgoals = (task.get("subgoals") or []) if isinstance(task, dict) else []
    i = int(info.get("subgoal_index") or 0)
    if not subgoals:
        return None
    g = subgoals[min(i, len(subgoals) - 1)]
    return (g["block"], g["other"]) if g.get("kind") == "push" and g.get("other") else None


def expert_of(policy: Any) -> Any | None:
    """The noiseless expert inside a trunk policy (a deep copy, so the trunk's is untouched)."""
    if isinstance(policy, NoisyPolicy):
        policy = policy.expert
    if isinstance(policy, TaskOracle):
        return copy.deepcopy(policy)
    if isinstance(policy, PlayPolicy) and policy.current is not None:
        return copy.deepcopy(policy.current)
    return None


class _Info:
    """Builds the ``info`` a scripted controller reads from the branch's simulated state."""

    def __init__(self, scene: S.Scene, trunk_info: dict[str, Any]):
        self.scene = scene
        self.static = {k: trunk_info[k] for k in ("block_names", "block_set", "task", "subgoal_index")}

    def __call__(self) -> dict[str, Any]:
        return {**scene_state(self.scene), **self.static}


def _rotate(chunk: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return chunk @ np.array([[c, s], [-s, c]], np.float32)


class BranchRoller:
    """Rolls out the branches of the states of one trunk episode.

    The branches run in a second pybullet client (the *shadow*), built like the trunk's scene
    after its reset and synced to the trunk state at every branch point, so the trunk's own
    simulation is never stepped by a branch. Call :meth:`close` when the episode ends.
    """

    def __init__(self, env: LangTableEnv, k: int, horizon: int, propose: ProposeFn | None = None,
                 kinds: list[str] | None = None):
        """``kinds`` overrides the default mix (:func:`branch_plan`), e.g. ``["policy"] * 8``."""
        self.env, self.k, self.horizon, self.propose = env, int(k), int(horizon), propose
        self.kinds = branch_plan(self.k, propose is not None) if kinds is None else list(kinds)
        if len(self.kinds) != self.k or any(k not in KINDS for k in self.kinds):
            raise ValueError(f"need {self.k} branch kinds from {KINDS}, got {self.kinds}")
        if "policy" in self.kinds and propose is None:
            raise ValueError("policy branches need a proposer")
        trunk = env.scene
        xy, yaw, _ = trunk.block_poses()
        self.shadow = S.Scene((trunk.image_h, trunk.image_w))
        self.shadow.build(trunk.block_names, xy, yaw, trunk.target)
        self._dir = tempfile.TemporaryDirectory(prefix="swmctl-branch-")
        self._syncs = 0

    def close(self) -> None:
        self.shadow.close()
        self._dir.cleanup()

    def __enter__(self) -> "BranchRoller":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def roll(self, step: int, trunk_policy: Any, info: dict[str, Any], rng: np.random.Generator
             ) -> tuple[list[np.ndarray], list[dict[str, np.ndarray]], list[int], int]:
        """Branches from the current trunk state (step ``step``): actions, states, kind indices and
        simulated steps. The simulation is restored to the trunk state afterwards."""
        scene = self.shadow
        self._syncs += 1  # a new file name each time (pybullet caches files by name)
        scene.copy_state_from(self.env.scene, os.path.join(self._dir.name, f"trunk_{self._syncs}.bullet"))
        names = list(info["block_names"])
        read = _Info(scene, info)
        snap = scene.save_state()
        start_state = self.env.state()  # the trunk's own reading: entry 0 is exactly the trunk state
        policy_chunks = None
        n_policy = self.kinds.count("policy")
        if n_policy:
            policy_chunks = np.asarray(self.propose(n_policy), np.float32)[:, : self.horizon]
        actions, states, kinds = [], [], []
        oracle_chunk: np.ndarray | None = None
        used_policy = 0
        try:
            for kind in self.kinds:
                controller, chunk = None, None
                noise = 0.0
                if kind in ("oracle", "oracle_noise"):
                    controller = expert_of(trunk_policy) or self._random_oracle(info, names, rng, push=True)
                    if kind == "oracle_noise":
                        noise = float(np.exp(rng.uniform(*np.log(NOISE_RANGE))))
                elif kind == "oracle_rotated":
                    base = oracle_chunk if oracle_chunk is not None else self._sweep(info, names, rng)
                    sign = rng.choice([-1.0, 1.0])
                    chunk = _rotate(base, sign * np.deg2rad(rng.uniform(20.0, 180.0)))
                elif kind in ("other_push", "other_reach"):
                    controller = self._random_oracle(info, names, rng, push=kind == "other_push")
                elif kind == "push_away":
                    controller = self._push_away(info, names, rng)
                    # the controller is deterministic: noise (as oracle_noise) makes several differ
                    noise = float(np.exp(rng.uniform(*np.log(NOISE_RANGE))))
                elif kind == "sweep":
                    chunk = self._sweep(info, names, rng)
                elif kind == "random":
                    chunk = rng.uniform(-RANDOM_LIMIT, RANDOM_LIMIT, (self.horizon, 2)).astype(np.float32)
                elif kind == "policy":
                    chunk = policy_chunks[used_policy]
                    used_policy += 1
                a, st = self._run(controller, chunk, noise, read, rng, start_state)
                scene.restore_state(snap)
                if kind == "oracle":
                    oracle_chunk = a
                actions.append(a)
                states.append(st)
                kinds.append(KINDS.index(kind))
        finally:
            scene.discard_state(snap)
        return actions, states, kinds, len(self.kinds) * self.horizon

    def _run(self, controller: Any, chunk: np.ndarray | None, noise: float, read: _Info,
             rng: np.random.Generator, start_state: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        seq, traj = [], [start_state]
        for t in range(self.horizon):
            if controller is not None:
                a = np.asarray(controller.act(read()), np.float64)
                if noise:
                    a = a + rng.normal(0.0, noise, 2)
            else:
                a = np.asarray(chunk[t], np.float64)
            a = np.clip(a, -ACTION_LIMIT, ACTION_LIMIT).astype(np.float32)
            self.shadow.step(a)
            seq.append(a)
            traj.append(scene_state(self.shadow))
        return np.stack(seq), {k: np.stack([s[k] for s in traj]) for k in traj[0]}

    def _random_oracle(self, info: dict[str, Any], names: list[str], rng: np.random.Generator,
                       push: bool) -> SubgoalOracle:
        a, b = rng.choice(len(names), size=2, replace=False)
        g = Subgoal("push", names[a], other=names[b]) if push else Subgoal("reach", names[a])
        return SubgoalOracle(g, names)

    def _push_away(self, info: dict[str, Any], names: list[str], rng: np.random.Generator) -> SubgoalOracle:
        """The separate oracle on the current push subgoal's pair: its block pushed from its partner."""
        goal = current_push(info)
        if goal is None:
            a, b = (names[i] for i in rng.choice(len(names), size=2, replace=False))
        else:
            a, b = goal
        return SubgoalOracle(Subgoal("separate", a, avoid=(b,)), names)

    def _sweep(self, info: dict[str, Any], names: list[str], rng: np.random.Generator) -> np.ndarray:
        peg = np.asarray(info["peg_xy"], np.float64)
        target = np.asarray(info["block_xy"], np.float64)[rng.integers(len(names))]
        ang = np.arctan2(*(target - peg)[::-1]) + np.deg2rad(rng.uniform(-30.0, 30.0))
        speed = rng.uniform(0.01, ACTION_LIMIT)
        step = speed * np.array([np.cos(ang), np.sin(ang)])
        return np.tile(np.clip(step, -ACTION_LIMIT, ACTION_LIMIT).astype(np.float32), (self.horizon, 1))


def stack_branches(starts: list[int], kinds: list[int], actions: list[np.ndarray],
                   states: list[dict[str, np.ndarray]]) -> BranchSet | None:
    return BranchSet.stack(starts, kinds, actions, states, KINDS) if starts else None
