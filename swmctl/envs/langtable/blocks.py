"""LangTable blocks: names, colours and prism footprints (built procedurally, no asset files)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

COLORS: dict[str, tuple[float, float, float]] = {
    "red": (1.0, 0.4, 0.4),
    "blue": (0.4, 0.4, 1.0),
    "green": (0.4, 1.0, 0.4),
    "yellow": (1.0, 1.0, 0.4),
    "purple": (1.0, 0.4, 1.0),
}
SHAPES = ("moon", "cube", "pentagon", "star")

# Language-Table's BLOCK_8 (training) and the paper's NOVEL_8 (out-of-distribution) sets.
BLOCK_SETS: dict[str, tuple[str, ...]] = {
    "train": ("red_moon", "red_pentagon", "blue_moon", "blue_cube",
              "green_cube", "green_star", "yellow_star", "yellow_pentagon"),
    "ood": ("red_cube", "red_star", "blue_star", "purple_pentagon",
            "green_moon", "green_pentagon", "yellow_moon", "purple_cube"),
}
ALL_BLOCKS = tuple(sorted(set(BLOCK_SETS["train"]) | set(BLOCK_SETS["ood"])))

BLOCK_HEIGHT = 0.0381
CUBE_SIDE = 0.03965
PENTAGON_RADIUS = 0.0235
STAR_OUTER, STAR_INNER = 0.0240, 0.0150  # a "fat" five-pointed star, ~44 x 41 mm
MOON_OUTER = 0.02625  # crescent 52.5 mm wide ...
MOON_CENTRE_THICKNESS = 0.012  # ... and ~26 mm deep


def color_of(block: str) -> str:
    return block.split("_", 1)[0]


def shape_of(block: str) -> str:
    return block.split("_", 1)[1]


def display_name(block: str) -> str:
    """'red_moon' -> 'red moon' (the wording questions use)."""
    return block.replace("_", " ")


def _regular(n: int, radius: float, phase: float = np.pi / 2) -> np.ndarray:
    a = phase + 2 * np.pi * np.arange(n) / n
    return np.stack([radius * np.cos(a), radius * np.sin(a)], 1)


def _crescent(n_arc: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Outer and inner arcs of a crescent, both from (+R, 0) to (-R, 0)."""
    r = MOON_OUTER
    # The inner circle passes through the horns (+-R, 0): (r_in - c)(r_in + c) = R^2.
    gap = r - MOON_CENTRE_THICKNESS
    total = r * r / gap
    r_in, c = (total + gap) / 2, (total - gap) / 2
    t = np.linspace(0.0, np.pi, n_arc)
    outer = np.stack([r * np.cos(t), r * np.sin(t)], 1)
    a0 = np.arctan2(c, r)  # angle of the horns seen from the inner centre (0, -c)
    ti = np.linspace(a0, np.pi - a0, n_arc)
    inner = np.stack([r_in * np.cos(ti), -c + r_in * np.sin(ti)], 1)
    shift = np.array([0.0, -r / 2])  # centre the bounding box on the body origin
    return outer + shift, inner + shift


@lru_cache(maxsize=None)
def footprint(shape: str) -> np.ndarray:
    """The convex collision footprint (N, 2) of a shape, counter-clockwise, in metres."""
    if shape == "cube":
        s = CUBE_SIDE / 2
        return np.array([[s, s], [-s, s], [-s, -s], [s, -s]])
    if shape == "pentagon":
        return _regular(5, PENTAGON_RADIUS)
    if shape == "star":
        return _regular(5, STAR_OUTER)  # the original collides the star as its pentagon hull
    if shape == "moon":
        outer, _ = _crescent()
        return outer  # a "D": the crescent's convex hull
    raise ValueError(f"unknown shape {shape!r}")


@lru_cache(maxsize=None)
def visual_mesh(shape: str) -> tuple[list[list[float]], list[int]]:
    """Vertices and triangle indices of the shape's prism as drawn (concave for star and moon)."""
    h = BLOCK_HEIGHT / 2
    if shape in ("cube", "pentagon"):
        poly = footprint(shape)
        return _convex_prism(poly, h)
    if shape == "star":
        ring = np.empty((10, 2))
        ring[0::2] = _regular(5, STAR_OUTER)
        ring[1::2] = _regular(5, STAR_INNER, phase=np.pi / 2 + np.pi / 5)
        return _fan_prism(ring, h)
    if shape == "moon":
        outer, inner = _crescent()
        return _strip_prism(outer, inner, h)
    raise ValueError(f"unknown shape {shape!r}")


def _convex_prism(poly: np.ndarray, h: float) -> tuple[list[list[float]], list[int]]:
    n = len(poly)
    verts = [[x, y, -h] for x, y in poly] + [[x, y, h] for x, y in poly]
    idx: list[int] = []
    for i in range(1, n - 1):
        idx += [0, i + 1, i, n, n + i, n + i + 1]
    for i in range(n):
        j = (i + 1) % n
        idx += [i, j, n + j, i, n + j, n + i]
    return verts, idx


def _fan_prism(ring: np.ndarray, h: float) -> tuple[list[list[float]], list[int]]:
    """A star-shaped polygon triangulated as a fan around its centre."""
    n = len(ring)
    verts = [[0.0, 0.0, -h], [0.0, 0.0, h]] + [[x, y, -h] for x, y in ring] + [[x, y, h] for x, y in ring]
    idx: list[int] = []
    for i in range(n):
        j = (i + 1) % n
        bi, bj, ti, tj = 2 + i, 2 + j, 2 + n + i, 2 + n + j
        idx += [0, bj, bi, 1, ti, tj, bi, bj, tj, bi, tj, ti]
    return verts, idx


def _strip_prism(outer: np.ndarray, inner: np.ndarray, h: float) -> tuple[list[list[float]], list[int]]:
    """A crescent: a quad strip between its outer and inner arcs."""
    n = len(outer)
    ring = np.concatenate([outer, inner[::-1]])  # closed boundary, outer then inner reversed
    m = len(ring)
    verts = [[x, y, -h] for x, y in ring] + [[x, y, h] for x, y in ring]
    idx: list[int] = []
    for i in range(n - 1):
        o0, o1 = i, i + 1
        i0, i1 = m - 1 - i, m - 2 - i  # inner[i] and inner[i+1] in the reversed half
        idx += [o0, i1, o1, o0, i0, i1]  # bottom
        idx += [m + o0, m + o1, m + i1, m + o0, m + i1, m + i0]  # top
    for i in range(m):
        j = (i + 1) % m
        idx += [i, j, m + j, i, m + j, m + i]
    return verts, idx


def block_radius(block: str) -> float:
    """Radius of the footprint's circumscribed circle (used by the oracles for clearance)."""
    return float(np.max(np.linalg.norm(footprint(shape_of(block)), axis=1)))
