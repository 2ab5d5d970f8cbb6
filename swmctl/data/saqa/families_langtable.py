"""LangTable question families (thresholds from the SWM authors' generator, see swm.md).

Image axes as the questions use them: "up" is -x (towards the robot), "left" is -y.
States: ``peg_xy`` (T+1, 2), ``block_xy`` (T+1, 8, 2).
"""

from __future__ import annotations

import numpy as np

from swmctl.data.saqa.family import Combos, Family, States, angle_cos, dist

TOUCH_DIST = 0.05  # block-block and peg-block centre distance for "touching"
MOVE_DIST = 0.04  # displacement / distance change for the relative families
NEAR_PAIR = 0.15  # block-block direction questions are asked only about nearby pairs
# Direction relations ("above", "left of"): the true sector is +-45 deg around the direction, but
# labels within 10 deg of a sector edge are ambiguous in the image, so such questions are skipped.
REL_YES_DEG, REL_NO_DEG = 35.0, 55.0
MIN_REL_DIST = 0.01  # objects this close have no meaningful direction
CARDINAL_DEG, DIAGONAL_DEG = 20.0, 30.0  # "moved <direction>" angle tolerances

_UP, _DOWN, _LEFT, _RIGHT = (-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)
_S = 1.0 / np.sqrt(2.0)

REL_KEYS = ("above", "below", "left_of", "right_of")
REL_TEXT = ("above", "below", "to the left of", "to the right of")
REL_DIRS = np.array([_UP, _DOWN, _LEFT, _RIGHT])

MOTION_KEYS = ("up", "down", "left", "right", "up_left", "up_right", "down_left", "down_right")
MOTION_TEXT = ("up", "down", "left", "right", "up and to the left", "up and to the right",
               "down and to the left", "down and to the right")
MOTION_DIRS = np.array([_UP, _DOWN, _LEFT, _RIGHT, (-_S, -_S), (-_S, _S), (_S, -_S), (_S, _S)])
MOTION_COS = np.cos(np.deg2rad([CARDINAL_DEG] * 4 + [DIAGONAL_DEG] * 4))

# Nine board regions: rows top/centre/bottom at x = 0.125/0.35/0.575, columns left/centre/right
# at y = -0.3048/0/0.3048. Yes within 0.1 m of the centre anchor, 0.115 m of any other.
REGION_KEYS = ("top_left", "top", "top_right", "left", "center", "right", "bottom_left", "bottom", "bottom_right")
REGION_TEXT = ("top left corner", "top middle", "top right corner", "middle left", "center", "middle right",
               "bottom left corner", "bottom middle", "bottom right corner")
REGION_ANCHORS = np.array([(x, y) for x in (0.125, 0.35, 0.575) for y in (-0.3048, 0.0, 0.3048)])
REGION_RADIUS = np.array([0.1 if k == "center" else 0.115 for k in REGION_KEYS])

STATE_KEYS = ("peg_xy", "block_xy")


def _blocks(states: States, t: np.ndarray) -> np.ndarray:
    return np.asarray(states["block_xy"], dtype=np.float64)[t]  # (N, 8, 2)


def _peg(states: States, t: np.ndarray) -> np.ndarray:
    return np.asarray(states["peg_xy"], dtype=np.float64)[t][:, None, :]  # (N, 1, 2)


def _all(shape: tuple[int, ...]) -> np.ndarray:
    return np.ones(shape, dtype=bool)


def _relation(v: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Is vector ``v`` (N, K, 2) pointing along REL_DIRS[x]? Returns (pred, unambiguous)."""
    c = angle_cos(v, REL_DIRS[x][None])
    n = np.linalg.norm(v, axis=-1)
    pred = c > np.cos(np.deg2rad(45.0))
    clear = (c >= np.cos(np.deg2rad(REL_YES_DEG))) | (c <= np.cos(np.deg2rad(REL_NO_DEG)))
    return pred, clear & (n > MIN_REL_DIST)


def _moved_dir(d: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Displacement ``d`` (N, K, 2) at least MOVE_DIST and within the angle of MOTION_DIRS[x]."""
    c = angle_cos(d, MOTION_DIRS[x][None])
    return (np.linalg.norm(d, axis=-1) >= MOVE_DIST) & (c >= MOTION_COS[x][None])


def block_touching_block(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    p = _blocks(s, j)
    pred = dist(p[:, c.a], p[:, c.b]) < TOUCH_DIST
    return pred, _all(pred.shape)


def peg_touching_block(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    pred = dist(_peg(s, j), _blocks(s, j)[:, c.a]) < TOUCH_DIST
    return pred, _all(pred.shape)


def block_in_region(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    pred = dist(_blocks(s, j)[:, c.a], REGION_ANCHORS[c.x][None]) < REGION_RADIUS[c.x][None]
    return pred, _all(pred.shape)


def peg_direction_of_block(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    return _relation(_peg(s, j) - _blocks(s, j)[:, c.a], c.x)


def block_direction_of_block(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    p = _blocks(s, j)
    v = p[:, c.a] - p[:, c.b]
    pred, ok = _relation(v, c.x)
    return pred, ok & (np.linalg.norm(v, axis=-1) < NEAR_PAIR)


def block_moved_direction(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    pred = _moved_dir(_blocks(s, j)[:, c.a] - _blocks(s, i)[:, c.a], c.x)
    return pred, _all(pred.shape)


def block_moved(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    pred = dist(_blocks(s, j)[:, c.a], _blocks(s, i)[:, c.a]) >= MOVE_DIST
    return pred, _all(pred.shape)


def peg_moved_direction(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    d = _peg(s, j) - _peg(s, i)  # (N, 1, 2)
    pred = _moved_dir(np.broadcast_to(d, (len(i), len(c), 2)), c.x)
    return pred, _all(pred.shape)


def blocks_closer(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    pi, pj = _blocks(s, i), _blocks(s, j)
    pred = dist(pi[:, c.a], pi[:, c.b]) - dist(pj[:, c.a], pj[:, c.b]) > MOVE_DIST
    return pred, _all(pred.shape)


def peg_closer_to_block(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    before = dist(_peg(s, i), _blocks(s, i)[:, c.a])
    after = dist(_peg(s, j), _blocks(s, j)[:, c.a])
    pred = before - after > MOVE_DIST
    return pred, _all(pred.shape)


FAMILIES: tuple[Family, ...] = (
    Family("block_touching_block", "langtable", False, ("a", "b"), block_touching_block,
           f"block centres closer than {TOUCH_DIST} m", "pair"),
    Family("peg_touching_block", "langtable", False, ("target",), peg_touching_block,
           f"peg within {TOUCH_DIST} m of the block centre", "one"),
    Family("block_in_region", "langtable", False, ("a", "region"), block_in_region,
           "block within 0.1 m (centre) / 0.115 m (others) of a board anchor", "one_x",
           REGION_KEYS, REGION_TEXT),
    Family("peg_direction_of_block", "langtable", False, ("direction", "target"), peg_direction_of_block,
           "peg - block points within 45 deg of the direction (35-55 deg skipped)", "one_x",
           REL_KEYS, REL_TEXT),
    Family("block_direction_of_block", "langtable", False, ("a", "direction", "b"), block_direction_of_block,
           f"a - b points within 45 deg of the direction; pairs nearer than {NEAR_PAIR} m only", "pair_x",
           REL_KEYS, REL_TEXT),
    Family("block_moved_direction", "langtable", True, ("a", "direction"), block_moved_direction,
           f"block displaced >= {MOVE_DIST} m within {CARDINAL_DEG:.0f} (cardinal) / {DIAGONAL_DEG:.0f} "
           "(diagonal) deg of the direction", "one_x", MOTION_KEYS, MOTION_TEXT),
    Family("block_moved", "langtable", True, ("a",), block_moved,
           f"block displaced >= {MOVE_DIST} m", "one"),
    Family("peg_moved_direction", "langtable", True, ("direction",), peg_moved_direction,
           f"peg displaced >= {MOVE_DIST} m within the direction's angle", "x", MOTION_KEYS, MOTION_TEXT),
    Family("blocks_closer", "langtable", True, ("a", "b"), blocks_closer,
           f"block-block distance shrank by more than {MOVE_DIST} m", "pair"),
    Family("peg_closer_to_block", "langtable", True, ("target",), peg_closer_to_block,
           f"peg-block distance shrank by more than {MOVE_DIST} m", "one"),
)
