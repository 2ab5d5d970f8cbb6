"""Counterfactual branches for the OGBench cube world: alternative action chunks from one trunk state.

At a branch point the trunk's whole ``MjData`` is copied (``mj_copyData``) into a second state
env of the same model, the *shadow*, with the few Python attributes of OGBench's env that the
next step reads. Each branch runs ``horizon`` 10 Hz actions there (physics only, no rendering),
its privileged states are computed from the saved qpos/qvel exactly as the trunk's, and the
shadow is re-synced for the next branch. The trunk env is never stepped by a branch, so the
trunk is bit-identical with and without branches.

Why a full ``mj_copyData`` and not ``mj_setState`` + ``mj_forward``: OGBench's ``set_control``
reads the pinch site pose left by the previous ``mj_step`` (computed one 2 ms substep before
the step's end), so restoring the integration state and re-running the forward pass changes the
next action's IK target; copying every derived field as well reproduces the trunk exactly.

The chunks span what a planner compares from one start:

- ``oracle``: the trunk's own Markov oracle (a deep copy, closed loop; the noiseless expert
  inside a noisy trunk; an oracle of a random stack subgoal for play / random trunks);
- ``oracle_noise``: the same closed-loop oracle with OGBench's noisy-data noise shape
  (std ``xi * (1, 1, 1, 3, 10)``), ``xi`` cycling through ``NOISE_SCALES`` at each point;
- ``oracle_rotated``: the oracle branch's chunk with dx, dy rotated by 20-180 degrees, open loop;
- ``oracle_flipped``: the oracle branch's chunk with the gripper channel negated, open loop;
- ``other_grasp`` / ``other_stack`` / ``other_reach``: oracles of another subgoal (pick up
  another cube; stack another pair; reach another cube);
- ``random``: uniform random actions in [-1, 1]^5;
- ``policy``: samples of a base policy, open loop (given as a proposer, e.g. by
  benchmarks/value_ranking.py; never in the default mix).
"""

from __future__ import annotations

import copy
from typing import Any, Callable

import numpy as np

from swmctl.data.episode import BranchSet
from swmctl.envs.ogbench_cube.oracles import ExpertPolicy, GraspPolicy, MarkovPolicy, NoisyPolicy, Policy
from swmctl.envs.ogbench_cube.predicates import NUM_CUBES, ContactModel, compute_states
from swmctl.envs.ogbench_cube.tasks import Task
from swmctl.errors import SwmctlError

KINDS = ("oracle", "oracle_noise", "oracle_rotated", "oracle_flipped", "other_grasp", "other_stack",
         "other_reach", "random", "policy")
# The order kinds are assigned in (cycled for K beyond its length): every kind but "policy" within
# the first 9, "oracle" first because the rotated and flipped kinds replay its chunk.
_MIX = ("oracle", "oracle_noise", "other_stack", "oracle_rotated", "oracle_noise", "other_grasp",
        "oracle_flipped", "random", "other_reach", "oracle_noise", "other_stack", "oracle_rotated")
NOISE_SCALES = (0.03, 0.1, 0.3)  # xi of the successive oracle_noise branches of one point
NOISE_SHAPE = np.array([1.0, 1.0, 1.0, 3.0, 10.0])  # OGBench's noisy data: std per channel / xi
ROTATE_DEG = (20.0, 180.0)
# OGBench env attributes (beyond MjData) that a step reads: the target cube and its success flag.
ENV_ATTRS = ("_target_block", "_target_task", "_success")
# Model sizes that must agree for mj_copyData between the trunk env and the shadow.
_SIZES = ("nq", "nv", "na", "nu", "nmocap", "nbody", "ngeom", "nsite", "nuserdata")

_SHADOW: list[Any] = []  # per-process shadow state env (creating one takes seconds)

# A policy proposer: ``propose(n) -> (n, >= horizon, 5)`` chunks for the current trunk state.
ProposeFn = Callable[[int], np.ndarray]


def branch_plan(k: int) -> list[str]:
    """The kinds of the ``k`` branches of one point."""
    return [_MIX[i % len(_MIX)] for i in range(k)]


def shadow_env() -> Any:
    """The process's shadow state env (cached)."""
    if not _SHADOW:
        from swmctl.envs.ogbench_cube.env import make_cube_env

        env = make_cube_env(ob_type="states", ood=False)
        env.reset(seed=0)  # compiles the model
        _SHADOW.append(env)
    return _SHADOW[0]


def _copy_policy(policy: Policy, env: Any, shadow: Any) -> Policy:
    """A deep copy of ``policy`` whose oracle refers to ``shadow`` instead of ``env`` (never copied)."""
    return copy.deepcopy(policy, {id(env): shadow, id(shadow): shadow})


def expert_of(policy: Policy) -> ExpertPolicy | None:
    """The noiseless Markov expert inside a trunk policy (not copied), or None."""
    if isinstance(policy, NoisyPolicy):
        policy = policy.base
    return policy if isinstance(policy, ExpertPolicy) else None


def _rotate_xy(chunk: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = chunk.copy()
    out[:, :2] = chunk[:, :2] @ np.array([[c, s], [-s, c]])
    return np.clip(out, -1.0, 1.0)


class BranchRoller:
    """Rolls out the branches of one trunk episode and collects them (:meth:`branch_set`)."""

    def __init__(self, env: Any, k: int, horizon: int, task: Task | None, contacts: ContactModel,
                 kinds: list[str] | None = None, propose: ProposeFn | None = None) -> None:
        """``kinds`` overrides the default mix (:func:`branch_plan`), e.g. ``["policy"] * 8`` with ``propose``."""
        self.env, self.k, self.horizon, self.task, self.contacts = env, int(k), int(horizon), task, contacts
        self.kinds = branch_plan(self.k) if kinds is None else list(kinds)
        self.propose = propose
        if len(self.kinds) != self.k or any(x not in KINDS for x in self.kinds):
            raise ValueError(f"need {self.k} branch kinds from {KINDS}, got {self.kinds}")
        if "policy" in self.kinds and propose is None:
            raise ValueError("policy branches need a proposer")
        self.shadow = shadow_env()
        bad = [n for n in _SIZES if getattr(env._model, n) != getattr(self.shadow._model, n)]
        if bad:
            raise SwmctlError(f"cannot branch: the trunk env's model differs from the state env's in {bad}")
        self.mujoco = contacts.mujoco
        self.starts: list[int] = []
        self.kind_idx: list[int] = []
        self.actions: list[np.ndarray] = []
        self.states: list[dict[str, np.ndarray]] = []
        self.steps = 0

    def _sync(self) -> None:
        """Put the shadow in the trunk's exact state (all of MjData, plus the env's target)."""
        self.mujoco.mj_copyData(self.shadow._data, self.shadow._model, self.env._data)
        for name in ENV_ATTRS:
            setattr(self.shadow, name, copy.copy(getattr(self.env, name)))
        self.shadow._reset_next_step = False

    def roll(self, step: int, policy: Policy, ob: Any, info: dict[str, Any], rng: np.random.Generator
             ) -> tuple[list[np.ndarray], list[dict[str, np.ndarray]]]:
        """All branches from the current trunk state (step ``step``; ``ob``/``info`` its reading).

        They are collected (:meth:`branch_set`) and also returned: this point's executed actions
        (H, 5) and privileged states (H + 1 entries), one per branch, in the order of ``kinds``.
        OGBench's oracles draw from the global ``np.random`` (the final pose of a Markov oracle):
        it is seeded from ``rng`` here and restored afterwards, so the trunk's stream is untouched.
        """
        saved = np.random.get_state()
        np.random.seed(int(rng.integers(2**32)))
        first = len(self.actions)
        try:
            self._roll(step, policy, ob, info, rng)
        finally:
            np.random.set_state(saved)
        return self.actions[first:], self.states[first:]

    def _roll(self, step: int, policy: Policy, ob: Any, info: dict[str, Any], rng: np.random.Generator) -> None:
        expert = expert_of(policy)
        if expert is not None:
            base: Policy = _copy_policy(expert, self.env, self.shadow)
        else:
            base = self._other_oracle("other_stack", ob, info, rng)
        oracle_chunk: np.ndarray | None = None
        n_noise = n_policy = 0
        proposed: np.ndarray | None = None
        if "policy" in self.kinds:
            proposed = np.asarray(self.propose(self.kinds.count("policy")), np.float64)[:, : self.horizon]
            proposed = np.clip(proposed, -1.0, 1.0)
        for kind in self.kinds:
            self._sync()
            controller: Policy | None = None
            chunk: np.ndarray | None = None
            xi = 0.0
            if kind in ("oracle", "oracle_noise"):
                controller = _copy_policy(base, self.env, self.shadow)
                if kind == "oracle_noise":
                    xi = NOISE_SCALES[n_noise % len(NOISE_SCALES)]
                    n_noise += 1
            elif kind in ("oracle_rotated", "oracle_flipped"):
                assert oracle_chunk is not None, "branch_plan puts 'oracle' first"
                if kind == "oracle_rotated":
                    angle = rng.choice([-1.0, 1.0]) * np.deg2rad(rng.uniform(*ROTATE_DEG))
                    chunk = _rotate_xy(oracle_chunk, angle)
                else:
                    chunk = oracle_chunk.copy()
                    chunk[:, 4] = -chunk[:, 4]
            elif kind == "random":
                chunk = rng.uniform(-1.0, 1.0, (self.horizon, 5))
            elif kind == "policy":
                assert proposed is not None
                chunk = proposed[n_policy]
                n_policy += 1
            else:
                controller = self._other_oracle(kind, ob, info, rng)
            actions, states = self._run(controller, chunk, xi, ob, info, rng)
            if kind == "oracle":
                oracle_chunk = actions
            self.starts.append(step)
            self.kind_idx.append(KINDS.index(kind))
            self.actions.append(actions)
            self.states.append(states)
            self.steps += self.horizon

    def _run(self, controller: Policy | None, chunk: np.ndarray | None, xi: float, ob: Any,
             info: dict[str, Any], rng: np.random.Generator) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """One chunk in the (synced) shadow: its executed actions and (H + 1) privileged states."""
        qpos, qvel, seq = [info["qpos"]], [info["qvel"]], []
        for t in range(self.horizon):
            if controller is not None:
                a = controller.act(self.shadow, ob, info)
                if xi:
                    a = np.clip(a + rng.normal(0.0, 1.0, 5) * xi * NOISE_SHAPE, -1.0, 1.0)
            else:
                a = chunk[t]
            ob, _, _, _, info = self.shadow.step(a)
            seq.append(a)
            qpos.append(info["qpos"])
            qvel.append(info["qvel"])
        # Labels from the saved states, as for the trunk (never a step's leftovers).
        states, _ = compute_states(self.contacts.model, np.asarray(qpos, np.float64), np.asarray(qvel, np.float64),
                                   contacts=self.contacts)
        return np.asarray(seq, np.float64), states

    def _other_oracle(self, kind: str, ob: Any, info: dict[str, Any], rng: np.random.Generator) -> MarkovPolicy:
        """A reset oracle of a subgoal other than the trunk's task."""
        task = self.task
        own = task.cube if task is not None else None
        cubes = [c for c in range(NUM_CUBES) if c != own]
        if kind == "other_stack":
            pairs = [(a, b) for a in range(NUM_CUBES) for b in range(NUM_CUBES)
                     if a != b and (task is None or task.kind != "stack" or (a, b) != (task.cube, task.base))]
            a, b = pairs[rng.integers(len(pairs))]
            oracle: MarkovPolicy = ExpertPolicy(Task("stack", a, b))
        elif kind == "other_grasp":
            c = cubes[rng.integers(len(cubes))]
            oracle = GraspPolicy(c, info[f"privileged/block_{c}_pos"])
        elif kind == "other_reach":
            oracle = ExpertPolicy(Task("reach", cubes[rng.integers(len(cubes))]))
        else:
            raise ValueError(f"not an other-subgoal kind: {kind!r}")
        oracle.reset(self.shadow, ob, info)
        return oracle

    def branch_set(self) -> BranchSet | None:
        """The collected branches (None when no point was reached); states keep the trunk's dtypes."""
        if not self.starts:
            return None
        return BranchSet.stack(self.starts, self.kind_idx, self.actions, self.states, KINDS, state_dtype=None)
