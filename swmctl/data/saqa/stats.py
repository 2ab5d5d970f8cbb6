"""Counts per family x answer x horizon bucket x split, their balanced version, and the table."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from rich.table import Table

from swmctl.data.saqa.splits import SPLITS

BUCKET_EDGES = (0, 1, 6, 11, 21, 41)  # bucket k holds horizons [edge_k, edge_{k+1})
BUCKET_LABELS = ("h=0", "h1-5", "h6-10", "h11-20", "h21-40", "h41+")


def bucket_of(h: np.ndarray) -> np.ndarray:
    return np.searchsorted(np.asarray(BUCKET_EDGES), np.asarray(h), side="right") - 1


class Counts:
    """A (family, answer, bucket, split) count array that can be filled chunk by chunk."""

    def __init__(self, families: Sequence[str], data: np.ndarray | None = None):
        self.families = list(families)
        shape = (len(self.families), 2, len(BUCKET_LABELS), len(SPLITS))
        self.data = np.zeros(shape, dtype=np.float64) if data is None else np.asarray(data, dtype=np.float64)

    def add(self, family: np.ndarray, answer: np.ndarray, horizon: np.ndarray, split: np.ndarray) -> None:
        idx = np.ravel_multi_index((family, answer.astype(np.int64), bucket_of(horizon), split), self.data.shape)
        self.data += np.bincount(idx, minlength=self.data.size).reshape(self.data.shape)

    def select(self, splits: Sequence[str]) -> np.ndarray:
        """(family, answer, bucket) counts summed over ``splits``."""
        return self.data[..., [SPLITS.index(s) for s in splits]].sum(-1)

    def to_json(self) -> dict[str, Any]:
        return {"families": self.families, "answers": ["no", "yes"], "buckets": list(BUCKET_LABELS),
                "splits": list(SPLITS), "counts": self.data.astype(np.int64).tolist()}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Counts":
        return cls(d["families"], np.array(d["counts"]))


def balanced(c: np.ndarray) -> np.ndarray:
    """Expected counts under :func:`balance_weights` sampling of the same number of rows.

    Every non-empty (family, answer) cell gets an equal share; within a cell the horizon mix
    stays as it was.
    """
    cell = c.sum(-1)  # (family, answer)
    n_cells = int((cell > 0).sum())
    if n_cells == 0:
        return c.copy()
    share = c.sum() / n_cells
    scale = np.where(cell > 0, share / np.maximum(cell, 1e-12), 0.0)
    return c * scale[..., None]


def balance_weights(family: np.ndarray, answer: np.ndarray) -> np.ndarray:
    """Per-row sampling weights (mean 1) that make every (family, answer) cell equally likely.

    ``family`` is any per-row integer or string label; feed the result to e.g.
    ``torch.utils.data.WeightedRandomSampler``.
    """
    _, fam = np.unique(np.asarray(family), return_inverse=True)
    cell = fam.astype(np.int64) * 2 + np.asarray(answer, dtype=np.int64)
    counts = np.bincount(cell)
    n_cells = int((counts > 0).sum())
    if len(cell) == 0:
        return np.zeros(0)
    return len(cell) / (n_cells * counts[cell].astype(np.float64))


def render_table(c: np.ndarray, families: Sequence[str], title: str) -> Table:
    """Rich table: two rows per family (answer yes / no), one column per horizon bucket, the
    total, and the family's yes-rate."""
    used = [k for k in range(len(BUCKET_LABELS)) if c[..., k].sum() > 0]
    t = Table(title=title, title_justify="left")
    t.add_column("family")
    t.add_column("answer")
    for k in used:
        t.add_column(BUCKET_LABELS[k], justify="right")
    t.add_column("total", justify="right")
    t.add_column("yes-rate", justify="right")
    rows = [(name, c[f]) for f, name in enumerate(families)] + [("all", c.sum(0))]
    for name, fc in rows:
        yes, no = fc[1].sum(), fc[0].sum()
        if yes + no == 0:
            continue
        rate = f"{100 * yes / (yes + no):.1f}%"
        t.add_row(name, "yes", *[f"{fc[1, k]:.0f}" for k in used], f"{yes:.0f}", rate)
        t.add_row("", "no", *[f"{fc[0, k]:.0f}" for k in used], f"{no:.0f}", "", end_section=True)
    return t


def stats_tables(counts: Counts, splits: Sequence[str] = ("train",)) -> list[Table]:
    """The as-generated table and the after-balancing (sampling weights) table for ``splits``."""
    c = counts.select(splits)
    which = "+".join(splits)
    return [render_table(c, counts.families, f"SAQA counts ({which}) as generated"),
            render_table(balanced(c), counts.families,
                         f"SAQA counts ({which}) after balancing (expected under balance_weights sampling)")]
