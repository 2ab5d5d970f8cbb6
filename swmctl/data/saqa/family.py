"""What a question family is: slots, candidate slot combinations and a vectorised predicate.

A family's predicate is evaluated for many (start, end) state pairs of one episode and many slot
combinations at once: ``fn(states, i, j, combos)`` returns ``(pred, valid)``, two ``(N, K)`` bool
arrays for ``N`` index pairs and ``K`` combinations. ``pred`` is the truth of the family's
(positive) statement about ``S_j`` (current-state families) or about the change from ``S_i`` to
``S_j`` (relative families); ``valid`` is False where the question should not be asked (e.g. a
direction question about two blocks far apart, or one whose angle sits on a sector boundary).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

States = Mapping[str, np.ndarray]
Predicate = Callable[[States, np.ndarray, np.ndarray, "Combos"], tuple[np.ndarray, np.ndarray]]

# Slot names a template may use. Object slots index the world's object list; the others index
# the family's vocabulary (directions or board regions).
OBJECT_SLOTS = ("a", "b", "target")
VOCAB_SLOTS = ("direction", "region")


@dataclass(frozen=True)
class Combos:
    """K slot combinations: object indices ``a``/``b`` and vocabulary index ``x`` (-1 = unused)."""

    a: np.ndarray
    b: np.ndarray
    x: np.ndarray

    def __len__(self) -> int:
        return int(len(self.a))


@dataclass(frozen=True)
class Family:
    """One question family of one world."""

    name: str
    world: str  # "langtable" | "ogbench"
    relative: bool  # compares S_i with S_{i+h}; asked only for h > 0
    slots: tuple[str, ...]  # template slots, in the order of the object/vocab roles below
    fn: Predicate
    description: str
    combo_kind: str  # "one" | "pair" | "one_x" | "pair_x" | "x"
    vocab: tuple[str, ...] = ()  # keys of the direction/region vocabulary (slot "direction"/"region")
    vocab_text: tuple[str, ...] = ()  # how each key reads in a question

    def object_slots(self) -> tuple[str, ...]:
        return tuple(s for s in self.slots if s in OBJECT_SLOTS)

    def vocab_slot(self) -> str | None:
        return next((s for s in self.slots if s in VOCAB_SLOTS), None)

    def combos(self, n_objects: int) -> Combos:
        """Every slot combination for a world with ``n_objects`` objects (ordered pairs, a != b)."""
        nx = len(self.vocab)
        one = np.arange(n_objects)
        aa, bb = np.meshgrid(one, one, indexing="ij")
        off = aa != bb
        pa, pb = aa[off], bb[off]
        kind = self.combo_kind
        if kind == "one":
            a, b, x = one, np.full(n_objects, -1), np.full(n_objects, -1)
        elif kind == "pair":
            a, b, x = pa, pb, np.full(len(pa), -1)
        elif kind == "one_x":
            a, x = np.repeat(one, nx), np.tile(np.arange(nx), n_objects)
            b = np.full(len(a), -1)
        elif kind == "pair_x":
            a, b = np.repeat(pa, nx), np.repeat(pb, nx)
            x = np.tile(np.arange(nx), len(pa))
        elif kind == "x":
            x = np.arange(nx)
            a, b = np.full(nx, -1), np.full(nx, -1)
        else:  # a programming error in a family table, not user input
            raise ValueError(f"unknown combo kind {kind!r}")
        return Combos(a.astype(np.int64), b.astype(np.int64), x.astype(np.int64))


# --- geometry shared by the worlds --------------------------------------------------------------


def angle_cos(v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Cosine of the angle between vectors ``v`` (..., 2) and unit directions ``u`` (..., 2).

    Zero-length ``v`` gives cos = -1 so that it never counts as pointing anywhere.
    """
    n = np.linalg.norm(v, axis=-1)
    dot = (v * u).sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(n > 1e-9, dot / np.maximum(n, 1e-12), -1.0)
    return c


def dist(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.linalg.norm(p - q, axis=-1)
