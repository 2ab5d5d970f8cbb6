"""What every simulated world provides to the rest of swmctl.

A *world* (LangTable, OGBench cubes) is a module exposing a :class:`World` object. The data
layer only talks to this interface, so adding a world never touches ``swmctl.data``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from swmctl.data.episode import Episode


# Trunks driven by a proposer that reads the rendered frames (``policy_run`` names what proposes):
# a trained base policy, or a world model's planning agent (swmctl.planning.trunk).
PROPOSED_POLICIES = ("diffusion", "planner")


@dataclass(frozen=True)
class CollectConfig:
    """What to collect: the same config produces the same episode for the same seed."""

    env: str
    policy: str  # "expert" | "random" | "noisy" | "play" (which ones a world supports varies)
    task: str | None = None  # a task name such as "push_red_moon_to_blue_cube"; None for task-free data
    ood: bool = False  # out-of-distribution variant (LangTable: novel block set; OGBench: background)
    noise_scale: float | None = None  # noisy expert: Gaussian action noise (None = world default)
    random_prob: float | None = None  # noisy expert: probability of a uniform random action
    max_steps: int | None = None  # None = the world's episode length
    # Counterfactual branches: every ``branch_every`` trunk steps, ``branches`` alternative chunks
    # of ``branch_horizon`` actions are rolled out from the saved simulator state (physics only),
    # then the state is restored and the trunk goes on unchanged.
    branches: int = 0
    branch_every: int = 4
    branch_horizon: int = 16
    # The kinds of the ``branches`` chunks of every point, in order (names of the world's
    # ``branches.KINDS``); empty = the world's default mix.
    branch_kinds: tuple[str, ...] = ()
    policy_run: str | None = None  # --policy diffusion: the base-policy run folder; planner: the world model's
    extra: dict[str, Any] = field(default_factory=dict)  # world-specific options
    # --policy planner: a base-policy run whose samples the agent plans from (the eval's planner
    # over a base policy) and that become the 'policy' branches; None = the MPPI agent alone
    planner_base: str | None = None

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        # left out when empty, so the manifests of collections made before the fields still match
        if self.branch_kinds:
            d["branch_kinds"] = list(self.branch_kinds)
        else:
            del d["branch_kinds"]
        if self.planner_base is None:
            del d["planner_base"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "CollectConfig":
        d = dict(d)
        d["branch_kinds"] = tuple(d.get("branch_kinds") or ())
        return cls(**d)

    def check_branches(self) -> None:
        """One-line errors for branch options that cannot work (shared by every world)."""
        from swmctl.errors import SwmctlError

        for name in ("branches", "branch_every", "branch_horizon"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise SwmctlError(f"--{name.replace('_', '-')} must be an integer, got {v!r}")
        if self.branches < 0:
            raise SwmctlError(f"--branches must be >= 1 (or 0 for none), got {self.branches}")
        if self.branches and self.branch_every <= 0:
            raise SwmctlError(f"--branch-every must be >= 1, got {self.branch_every}")
        if self.branches and self.branch_horizon <= 0:
            raise SwmctlError(f"--branch-horizon must be >= 1, got {self.branch_horizon}")
        if self.branch_kinds and not self.branches:
            raise SwmctlError("--branch-kinds needs --branches")
        if self.branch_kinds and len(self.branch_kinds) != self.branches:
            raise SwmctlError(f"--branch-kinds names {len(self.branch_kinds)} kinds for --branches {self.branches}: "
                              "give one per branch (kind*n repeats one)")

    def check_branch_kinds(self, known: tuple[str, ...], has_policy: bool) -> None:
        """One-line errors for ``branch_kinds`` a world cannot roll out."""
        from swmctl.errors import SwmctlError

        unknown = [k for k in self.branch_kinds if k not in known]
        if unknown:
            raise SwmctlError(f"unknown branch kind {unknown[0]!r} for {self.env}: choose from {', '.join(known)}")
        if "policy" in self.branch_kinds and not has_policy:
            raise SwmctlError("branch kind 'policy' needs --policy diffusion --policy-run RUN "
                              "(or --policy planner --planner-base RUN)")

    @property
    def has_policy_samples(self) -> bool:
        """Whether a base policy proposes at the branch points (branch kind 'policy' can be rolled)."""
        return self.policy == "diffusion" or (self.policy == "planner" and self.planner_base is not None)

    def check_trunk_runs(self) -> None:
        """One-line errors for the runs of a proposed trunk (shared by every world): ``policy_run``
        is needed by, and only by, ``diffusion`` and ``planner``; ``planner_base`` by ``planner`` only."""
        from swmctl.errors import SwmctlError

        if self.planner_base is not None and self.policy != "planner":
            raise SwmctlError(f"--planner-base only applies to --policy planner, not {self.policy}")
        if self.policy == "diffusion" and not self.policy_run:
            raise SwmctlError("--policy diffusion needs --policy-run RUN_DIR (a base policy made by "
                              "'swmctl train --kind policy')")
        if self.policy == "planner" and not self.policy_run:
            raise SwmctlError("--policy planner needs --policy-run RUN_DIR (a world model made by 'swmctl train', "
                              "whose planning agent drives the trunk)")
        if self.policy not in PROPOSED_POLICIES and self.policy_run:
            raise SwmctlError(f"--policy-run only applies to --policy diffusion and planner, not {self.policy}")


def parse_branch_kinds(text: str | None) -> tuple[str, ...]:
    """``"policy*4,oracle,push_away*2"`` -> the seven kinds in order (``kind*n`` repeats a kind)."""
    from swmctl.errors import SwmctlError

    kinds: list[str] = []
    for item in (text or "").split(","):
        item = item.strip()
        if not item:
            continue
        name, _, count = item.partition("*")
        name = name.strip()
        try:
            n = int(count) if count else 1
        except ValueError:
            n = 0
        if not name or n < 1:
            raise SwmctlError(f"bad --branch-kinds entry {item!r}: write kind or kind*n with n >= 1")
        kinds += [name] * n
    return tuple(kinds)


@dataclass
class EpisodeTimings:
    """Where the time of one episode went (seconds)."""

    total: float = 0.0
    render: float = 0.0
    physics: float = 0.0
    branch: float = 0.0  # rolling out counterfactual branches (physics and their controllers)
    branch_states: int = 0  # simulated branch steps


class World(Protocol):
    name: str
    policies: tuple[str, ...]

    def check_config(self, cfg: CollectConfig) -> CollectConfig:
        """Validate ``cfg`` (raise :class:`~swmctl.errors.SwmctlError`) and fill world defaults."""

    def collect_episode(self, cfg: CollectConfig, seed: int) -> tuple[Episode, EpisodeTimings]:
        """Run one episode from ``reset(seed=seed)`` with the configured policy."""

    def env_meta(self, cfg: CollectConfig) -> dict[str, Any]:
        """Environment description stored with every shard (robomimic's ``env_args``)."""

    def object_names(self, attrs: dict[str, Any]) -> list[str]:
        """Display names ("red moon", "blue cube") of an episode's objects, in state order."""

    def image_positions(self, states: dict[str, np.ndarray], attrs: dict[str, Any]) -> np.ndarray:
        """Normalised (row, col) in [-1, 1] of every object, then the robot: (T+1, n_objects + 1, 2).

        Training-time targets from privileged state (the world model never sees them at inference).
        """

    def graded_points(self, states: dict[str, np.ndarray], attrs: dict[str, Any]) -> np.ndarray:
        """Every object, then the robot, in the space where the graded ranking loss measures
        distances: (T+1, n_objects + 1, D). Its unit is that of ``graded_rank_margin``."""


def policy_sampler(cfg: CollectConfig, proposer: Any) -> Any | None:
    """What draws a proposed trunk's 'policy' branches (``propose(n, generator)``): the base policy
    that drives a ``diffusion`` trunk, or the base a ``planner`` trunk plans from (None without one)."""
    if cfg.policy == "planner":
        return getattr(proposer, "base", None)
    return proposer
