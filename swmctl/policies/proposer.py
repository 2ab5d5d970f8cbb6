"""A trained base policy as the planners' proposer (``swmctl.planning.agent.Proposer``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from swmctl.errors import SwmctlError


class PolicyProposer:
    """Wraps a :class:`~swmctl.policies.diffusion.ClosedLoopPolicy`: sees every frame, proposes chunks."""

    def __init__(self, policy: Any, horizon: int) -> None:
        from swmctl.policies.diffusion import ClosedLoopPolicy

        if policy.config.horizon < horizon:
            raise SwmctlError(f"the base policy proposes {policy.config.horizon} actions, the planner needs {horizon}")
        self.policy, self.horizon = policy, int(horizon)
        self.loop = ClosedLoopPolicy(policy)

    @property
    def frames_needed(self) -> int:
        """How many of the latest frames a proposal reads (the policy's observation steps)."""
        return int(self.policy.config.obs_steps)

    def reset(self) -> None:
        self.loop.reset()

    def observe(self, frame: np.ndarray, info: dict[str, Any]) -> None:
        self.loop.observe(frame, info if self.policy.config.state_dim else None)

    def propose(self, n: int, generator: torch.Generator) -> np.ndarray:
        return self.loop.propose(n=n, generator=generator)[:, : self.horizon]


class IDQLProposer:
    """An IDQL agent as the proposer of a policy-only agent: each call returns the highest-Q of
    ``samples`` behaviour chunks (``n``, the agent's proposal count, is ignored: IDQL picks one)."""

    def __init__(self, agent: Any, samples: int | None = None) -> None:
        from swmctl.policies.diffusion import ClosedLoopPolicy

        self.agent = agent
        self.samples = int(samples if samples is not None else agent.config.num_samples)
        if self.samples < 1:
            raise SwmctlError(f"idql samples must be >= 1, got {self.samples}")
        self.loop = ClosedLoopPolicy(agent.behaviour)
        self.last_q: np.ndarray | None = None  # the Q of every sample at the last call

    @property
    def horizon(self) -> int:
        return int(self.agent.config.policy.horizon)

    @property
    def frames_needed(self) -> int:
        return int(self.agent.config.policy.obs_steps)

    def reset(self) -> None:
        self.loop.reset()

    def observe(self, frame: np.ndarray, info: dict[str, Any]) -> None:
        self.loop.observe(frame, info if self.agent.config.policy.state_dim else None)

    def propose(self, n: int, generator: torch.Generator) -> np.ndarray:
        frames, states = self.loop.history()
        best, self.last_q, _ = self.agent.act(frames, states, n=self.samples, generator=generator)
        return best[None]


def load_idql_proposer(path: str | Path, world: str, execute: int, samples: int | None = None) -> IDQLProposer:
    from swmctl.policies.idql import IDQLPolicy

    agent = IDQLPolicy.load(resolve_policy_checkpoint(path))
    if agent.config.policy.world != world:
        raise SwmctlError(f"the IDQL agent is for {agent.config.policy.world}, the evaluation for {world}")
    prop = IDQLProposer(agent, samples)
    if not 1 <= execute <= prop.horizon:
        raise SwmctlError(f"--execute must be in [1, {prop.horizon}] for an IDQL agent (it proposes {prop.horizon} actions)")
    return prop


def resolve_policy_checkpoint(path: str | Path) -> Path:
    """A policy run folder (its ``best/``) or a checkpoint folder itself."""
    p = Path(path)
    if not p.exists():
        raise SwmctlError(f"no such policy folder: {p}")
    for cand in (p / "best", p / "last", p):
        if (cand / "model.safetensors").is_file() and (cand / "config.json").is_file():
            return cand
    raise SwmctlError(f"{p} holds no base-policy checkpoint (config.json + model.safetensors)")


def load_proposer(path: str | Path, world: str, horizon: int) -> PolicyProposer:
    from swmctl.policies.diffusion import DiffusionPolicy

    policy = DiffusionPolicy.load(resolve_policy_checkpoint(path))
    if policy.config.world != world:
        raise SwmctlError(f"the base policy is for {policy.config.world}, the evaluation for {world}")
    return PolicyProposer(policy, horizon)
