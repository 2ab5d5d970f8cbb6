"""Held-out splits by episode seed, so future-QA accuracy is measured on unseen episodes.

A seed is a test seed either because it is listed (``--test-seeds 250-300``) or, with
``--test-fraction F``, because a fixed hash of the seed falls below F. The hash depends on the
seed alone (not on the generation seed or the collection), so the same seed lands in the same
split in every collection and every dataset: an expert and a random episode from the same reset
seed (same initial layout) never straddle train and test.

Rows from a collection whose config has ``ood: true`` go to ``ood_train``/``ood_test`` instead,
so they are never trained on by accident; ``ood_test`` is the OOD evaluation split.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from swmctl.errors import SwmctlError
from swmctl.utils.seeds import format_seed_spec, parse_seed_spec

SPLITS = ("train", "test", "ood_train", "ood_test")
DEFAULT_TEST_FRACTION = 0.1


def seed_hash01(seeds: np.ndarray) -> np.ndarray:
    """splitmix64 of each seed mapped to [0, 1): a fixed, well-mixed per-seed coin."""
    z = np.asarray(seeds, dtype=np.uint64) + np.uint64(0x9E3779B97F4A7C15)
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) / float(1 << 53)


@dataclass(frozen=True)
class SplitRule:
    test_seeds: frozenset[int] | None = None
    test_fraction: float | None = None

    def is_test(self, seeds: np.ndarray | list[int]) -> np.ndarray:
        s = np.asarray(seeds, dtype=np.int64)
        if self.test_seeds is not None:
            return np.isin(s, np.fromiter(self.test_seeds, dtype=np.int64, count=len(self.test_seeds)))
        return seed_hash01(s) < float(self.test_fraction or 0.0)

    def split_of(self, seed: int, ood: bool) -> str:
        test = bool(self.is_test([seed])[0])
        return SPLITS[int(test) + 2 * int(ood)]

    def describe(self) -> dict[str, Any]:
        if self.test_seeds is not None:
            return {"rule": "seeds", "test_seeds": format_seed_spec(sorted(self.test_seeds))}
        return {"rule": "fraction", "test_fraction": self.test_fraction, "hash": "splitmix64(seed) / 2^64"}


def make_rule(test_seeds: str | None = None, test_fraction: float | None = None) -> SplitRule:
    """Build the rule from the CLI options (``--test-seeds`` wins only if given alone)."""
    if test_seeds is not None and test_fraction is not None:
        raise SwmctlError("give --test-seeds or --test-fraction, not both")
    if test_seeds is not None:
        return SplitRule(test_seeds=frozenset(parse_seed_spec(test_seeds)))
    frac = DEFAULT_TEST_FRACTION if test_fraction is None else float(test_fraction)
    if not 0.0 <= frac < 1.0:
        raise SwmctlError(f"--test-fraction must be in [0, 1), got {frac}")
    return SplitRule(test_fraction=frac)
