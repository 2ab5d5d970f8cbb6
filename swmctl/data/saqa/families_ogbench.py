"""OGBench cube question families (predicates from ogbench.md).

States: ``gripper_pos`` (T+1, 3), ``cube_pos`` (T+1, 4, 3), ``grasped`` (T+1, 4),
``gripper_touching`` (T+1, 4), ``cube_touching`` (T+1, 4, 4). Contacts are read from the
simulator's contact list at collection time, so they are taken as given here.
"""

from __future__ import annotations

import numpy as np

from swmctl.data.saqa.family import Combos, Family, States, dist

ON_TOP_DZ = 0.03  # the top cube's centre is this much higher ...
ON_TOP_DXY = 0.03  # ... and horizontally this close
CLOSER_DIST = 0.04  # distance shrank by more than this (same as LangTable's relative threshold)

STATE_KEYS = ("gripper_pos", "cube_pos", "grasped", "gripper_touching", "cube_touching")


def _cubes(s: States, t: np.ndarray) -> np.ndarray:
    return np.asarray(s["cube_pos"], dtype=np.float64)[t]  # (N, 4, 3)


def _all(shape: tuple[int, ...]) -> np.ndarray:
    return np.ones(shape, dtype=bool)


def _touching(s: States, j: np.ndarray, c: Combos) -> np.ndarray:
    t = np.asarray(s["cube_touching"], dtype=bool)[j]  # (N, 4, 4)
    # Either direction of the contact counts, so an asymmetric contact matrix cannot flip answers.
    return t[:, c.a, c.b] | t[:, c.b, c.a]


def cube_grasped(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(s["grasped"], dtype=bool)[j][:, c.a]
    return pred, _all(pred.shape)


def gripper_touching_cube(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(s["gripper_touching"], dtype=bool)[j][:, c.a]
    return pred, _all(pred.shape)


def cube_touching_cube(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    pred = _touching(s, j, c)
    return pred, _all(pred.shape)


def cube_on_cube(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    p = _cubes(s, j)
    top, bottom = p[:, c.a], p[:, c.b]
    pred = (_touching(s, j, c) & (top[..., 2] - bottom[..., 2] > ON_TOP_DZ)
            & (dist(top[..., :2], bottom[..., :2]) < ON_TOP_DXY))
    return pred, _all(pred.shape)


def gripper_closer_to_cube(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    g = np.asarray(s["gripper_pos"], dtype=np.float64)
    before = dist(g[i][:, None], _cubes(s, i)[:, c.a])
    after = dist(g[j][:, None], _cubes(s, j)[:, c.a])
    pred = before - after > CLOSER_DIST
    return pred, _all(pred.shape)


def cube_closer_to_cube(s: States, i: np.ndarray, j: np.ndarray, c: Combos) -> tuple[np.ndarray, np.ndarray]:
    pi, pj = _cubes(s, i), _cubes(s, j)
    pred = dist(pi[:, c.a], pi[:, c.b]) - dist(pj[:, c.a], pj[:, c.b]) > CLOSER_DIST
    return pred, _all(pred.shape)


FAMILIES: tuple[Family, ...] = (
    Family("cube_grasped", "ogbench", False, ("a",), cube_grasped,
           "both gripper pads touch the cube", "one"),
    Family("gripper_touching_cube", "ogbench", False, ("target",), gripper_touching_cube,
           "any gripper geom touches the cube", "one"),
    Family("cube_touching_cube", "ogbench", False, ("a", "b"), cube_touching_cube,
           "a contact between the two cubes", "pair"),
    Family("cube_on_cube", "ogbench", False, ("a", "b"), cube_on_cube,
           f"touching, z_a - z_b > {ON_TOP_DZ} m and horizontal distance < {ON_TOP_DXY} m", "pair"),
    Family("gripper_closer_to_cube", "ogbench", True, ("target",), gripper_closer_to_cube,
           f"pinch-cube distance shrank by more than {CLOSER_DIST} m", "one"),
    Family("cube_closer_to_cube", "ogbench", True, ("a", "b"), cube_closer_to_cube,
           f"cube-cube distance shrank by more than {CLOSER_DIST} m", "pair"),
)
