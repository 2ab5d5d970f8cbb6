"""Frames on demand in closed-loop evaluation: the runner renders only the frames the agent reads
(the last ``frames_needed`` of each chunk), and the episode is the same as with every frame."""

from __future__ import annotations

import importlib.util
from collections import deque

import numpy as np
import pytest
from test_policy_diffusion import tiny_policy

from swmctl.errors import SwmctlError
from swmctl.evaluation.envs import make_eval_env
from swmctl.evaluation.runner import EvalConfig, run_episode
from swmctl.planning.agent import PlanningAgent, SubgoalProposers
from swmctl.policies.diffusion import ClosedLoopPolicy

TIMES = ("wall_s", "plan_s", "act_s")


class FrameProposer:
    """Proposes chunks computed from the pixels of the last two frames: a frame that was not
    rendered (None) in that window fails the test, and any other frame changes the actions."""

    frames_needed = 2

    def __init__(self, dim: int, scale: float) -> None:
        self.dim, self.scale = dim, scale

    def reset(self) -> None:
        self.history: deque = deque(maxlen=2)
        self.skipped = 0

    def observe(self, frame, info) -> None:  # noqa: ANN001
        self.skipped += frame is None
        self.history.append(None if frame is None else frame.astype(np.float64))

    def propose(self, n: int, generator) -> np.ndarray:  # noqa: ANN001
        assert all(f is not None for f in self.history), "a proposal read a frame that was not rendered"
        m = np.array([f.mean() + f[::7, ::5].std() for f in self.history])
        k = np.arange(16 * self.dim, dtype=np.float64).reshape(16, self.dim)
        chunk = self.scale * np.sin(k * 0.37 + m[-1] * 3.1 + (m[-1] - m[0]) * 40.0)
        return np.repeat(chunk[None].astype(np.float32), n, axis=0)


def _count_renders(env, world: str) -> list[int]:  # noqa: ANN001
    """Wrap the env's camera so that every render is counted."""
    owner, name = (env.scene, "render") if world == "langtable" else (env._renderer, "render")
    calls, render = [0], getattr(owner, name)

    def counted(*a, **k):  # noqa: ANN002, ANN003
        calls[0] += 1
        return render(*a, **k)

    setattr(owner, name, counted)
    return calls


def _episode(world: str, task: str, on_demand: bool, proposer, steps: int):  # noqa: ANN001
    env = make_eval_env(world, task, max_steps=steps)
    calls = _count_renders(env, world)
    agent = PlanningAgent(None, None, None, horizon=16, execute=4, proposer=proposer)
    cfg = EvalConfig(world=world, task=task, seeds=(3,), policy="stub", planner=None)
    rec = run_episode(cfg, 3, env, agent, frames_on_demand=on_demand)
    state = {k: np.array(v) for k, v in (env.state().items() if world == "langtable" else env.sim_reading[1].items())
             if isinstance(v, np.ndarray)}
    env.close()
    return {k: v for k, v in rec.items() if k not in TIMES}, state, calls[0]


@pytest.mark.parametrize("world, task, dim, scale", [
    ("langtable", "push_red_moon_to_blue_cube", 2, 0.03),
    pytest.param("ogbench", "stack_blue_yellow", 5, 0.8, marks=pytest.mark.skipif(
        importlib.util.find_spec("ogbench") is None, reason="ogbench is not installed")),
])
def test_the_episode_is_the_same_with_frames_on_demand(world, task, dim, scale):
    steps = 24
    full, full_state, full_renders = _episode(world, task, False, FrameProposer(dim, scale), steps)
    lazy_proposer = FrameProposer(dim, scale)
    lazy, lazy_state, lazy_renders = _episode(world, task, True, lazy_proposer, steps)
    assert lazy == full
    assert lazy_state.keys() == full_state.keys() and lazy_state
    for k in full_state:
        np.testing.assert_array_equal(lazy_state[k], full_state[k], err_msg=k)
    assert full["steps"] == steps and full_renders == steps + 1  # the reset frame and one per step
    # the reset frame, then the last two of each 4-action chunk
    assert lazy_renders == 1 + 2 * (steps // 4) and lazy_proposer.skipped == steps - 2 * (steps // 4)


def test_every_frame_is_rendered_for_a_proposer_that_does_not_say_what_it_reads():
    class Silent(FrameProposer):
        frames_needed = None

    p = Silent(2, 0.03)
    _, _, renders = _episode("langtable", "push_red_moon_to_blue_cube", True, p, 8)
    assert renders == 9 and p.skipped == 0
    agent = PlanningAgent(None, None, None, proposer=SubgoalProposers([FrameProposer(2, 0.03), Silent(2, 0.03)]))
    assert agent.frames_needed is None
    agent = PlanningAgent(None, None, None, proposer=SubgoalProposers([FrameProposer(2, 0.03)] * 2))
    assert agent.frames_needed == 2


def test_a_policy_refuses_to_propose_from_a_frame_that_was_not_rendered():
    loop = ClosedLoopPolicy(tiny_policy())
    frame = np.zeros((180, 320, 3), np.uint8)
    with pytest.raises(SwmctlError, match="first observation"):
        loop.observe(None, {"peg_xy": np.zeros(2)})
    loop.observe(frame, {"peg_xy": np.zeros(2)})
    loop.observe(None, {"peg_xy": np.zeros(2)})
    with pytest.raises(SwmctlError, match="not rendered"):
        loop.history()
    loop.observe(frame, {"peg_xy": np.zeros(2)})
    loop.observe(frame + 1, {"peg_xy": np.ones(2)})  # the skipped frame has left the 2-frame window
    frames, states = loop.history()
    assert frames.shape == (2, 180, 320, 3) and frames[1].max() == 1 and states.shape == (2, 2)
