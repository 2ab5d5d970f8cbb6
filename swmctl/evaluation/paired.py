"""Two evaluations of the same seeds compared seed by seed: the exact McNemar test.

Two agents run on the same seeds face the same start states, so their outcomes are paired. Only
the seeds that one wins and the other loses say which is better; the exact McNemar test asks
whether those discordant seeds split unevenly beyond chance (a two-sided binomial test at 1/2).
Comparing the two Wilson intervals instead ignores the pairing and is far less sensitive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swmctl.errors import SwmctlError
from swmctl.evaluation.intervals import wilson_interval
from swmctl.evaluation.records import load_episode_records


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value of ``only_a`` seeds won by A alone against ``only_b`` won
    by B alone: P(a split at least this uneven | each discordant seed is a fair coin)."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"counts must be >= 0, got {only_a} and {only_b}")
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def load_outcomes(folder: str | Path) -> dict[int, bool]:
    """seed -> success of an evaluation folder's finished episodes (``episodes/seed_<s>.json``)."""
    folder = Path(folder)
    episodes = folder / "episodes"
    if not episodes.is_dir():
        raise SwmctlError(f"{folder} is not an evaluation folder (no episodes/; run 'swmctl eval --out {folder}')")
    outcomes = {int(seed): bool(rec["success"]) for seed, rec in load_episode_records(episodes).items()}
    if not outcomes:
        raise SwmctlError(f"{folder} has no finished episodes yet")
    return outcomes


@dataclass(frozen=True)
class PairedComparison:
    """A against B on the seeds both finished."""

    seeds: tuple[int, ...]
    successes_a: int
    successes_b: int
    only_a: tuple[int, ...]  # seeds A won and B lost
    only_b: tuple[int, ...]
    p_value: float  # exact McNemar, two-sided
    unpaired_a: int  # seeds only A has finished (left out)
    unpaired_b: int

    def to_dict(self) -> dict[str, Any]:
        n = len(self.seeds)
        return {"episodes": n, "successes_a": self.successes_a, "successes_b": self.successes_b,
                "ci95_a": [round(100 * x, 2) for x in wilson_interval(self.successes_a, n)],
                "ci95_b": [round(100 * x, 2) for x in wilson_interval(self.successes_b, n)],
                "only_a": list(self.only_a), "only_b": list(self.only_b), "p_value": self.p_value,
                "unpaired_a": self.unpaired_a, "unpaired_b": self.unpaired_b}


def compare_outcomes(a: dict[int, bool], b: dict[int, bool]) -> PairedComparison:
    """Pair two seed -> success maps on their shared seeds."""
    seeds = tuple(sorted(set(a) & set(b)))
    if not seeds:
        raise SwmctlError("the two evaluations share no seed: nothing to pair")
    only_a = tuple(s for s in seeds if a[s] and not b[s])
    only_b = tuple(s for s in seeds if b[s] and not a[s])
    return PairedComparison(seeds, sum(a[s] for s in seeds), sum(b[s] for s in seeds), only_a, only_b,
                            mcnemar_exact(len(only_a), len(only_b)), len(set(a) - set(b)), len(set(b) - set(a)))


def compare_evals(a: str | Path, b: str | Path) -> PairedComparison:
    """:func:`compare_outcomes` of two evaluation folders."""
    return compare_outcomes(load_outcomes(a), load_outcomes(b))
