"""Privileged state and contact predicates, computed from a saved physics state.

Everything here starts from ``qpos``/``qvel``, runs ``mj_forward`` on a private ``MjData`` and
reads the resulting kinematics and contact list, so labels are a pure function of the state
that the frames are rendered from (never a step's leftovers).

Schema of :func:`compute_states` (T+1 entries each)::

    gripper_pos       (T+1, 3)     float32  pinch site position (m, world frame)
    gripper_opening   (T+1,)       float32  1 = fully open, 0 = fully closed
    cube_pos          (T+1, 4, 3)  float32  cube centres (red, blue, yellow, green)
    cube_yaw          (T+1, 4)     float32  rad, in (-pi, pi]
    grasped           (T+1, 4)     bool     cube touches a left pad AND a right pad
    gripper_touching  (T+1, 4)     bool     any gripper geom touches the cube
    cube_touching     (T+1, 4, 4)  bool     symmetric, diagonal False
    qpos, qvel        (T+1, nq/nv) float64  for replay
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swmctl.envs.ogbench_cube.gl import import_mujoco
from swmctl.envs.ogbench_cube.tasks import Task

NUM_CUBES = 4
GRIPPER_PREFIX = "ur5e/robotiq/"
STATE_KEYS = ("gripper_pos", "gripper_opening", "cube_pos", "cube_yaw", "grasped", "gripper_touching",
              "cube_touching", "qpos", "qvel")
# Paper's thresholds.
STACK_MIN_DZ = 0.015  # stack success: top cube higher by more than this
ON_TOP_MIN_DZ = 0.03  # on-top predicate
ON_TOP_MAX_XY = 0.03


class ContactModel:
    """Geom ids of the model, grouped for the contact predicates, and a scratch MjData."""

    def __init__(self, model: Any) -> None:
        mujoco = import_mujoco()
        self.mujoco = mujoco
        self.model = model
        self.data = mujoco.MjData(model)
        self.pinch_site = model.site("ur5e/robotiq/pinch").id
        self.opening_qadr = int(model.jnt_qposadr[model.joint("ur5e/robotiq/right_driver_joint").id])
        self.cube_qadr = [int(model.jnt_qposadr[model.joint(f"object_joint_{i}").id]) for i in range(NUM_CUBES)]
        # geom id -> cube index (-1 if none)
        self.geom_cube = np.full(model.ngeom, -1, dtype=np.int64)
        for i in range(NUM_CUBES):
            self.geom_cube[model.geom(f"object_{i}").id] = i
        body_names = [model.body(b).name for b in range(model.nbody)]
        self.geom_gripper = np.array([body_names[model.geom_bodyid[g]].startswith(GRIPPER_PREFIX)
                                      for g in range(model.ngeom)])
        self.geom_left_pad = np.zeros(model.ngeom, bool)
        self.geom_right_pad = np.zeros(model.ngeom, bool)
        for side, arr in (("left", self.geom_left_pad), ("right", self.geom_right_pad)):
            for k in (1, 2):
                arr[model.geom(f"{GRIPPER_PREFIX}{side}_pad{k}").id] = True

    def forward(self, qpos: np.ndarray, qvel: np.ndarray) -> Any:
        """Load a state into the scratch MjData and run mj_forward (kinematics + contacts)."""
        d = self.data
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        d.ctrl[:] = 0.0
        self.mujoco.mj_forward(self.model, d)
        return d

    def step_state(self, qpos: np.ndarray, qvel: np.ndarray) -> dict[str, np.ndarray]:
        """Privileged state of one saved physics state (schema keys, no T axis) plus ``pad_touching``.

        ``pad_touching`` (4,) bool, a gripper pad touches the cube, is returned for success
        checks but is not part of the stored schema.
        """
        d = self.forward(qpos, qvel)
        grip = np.zeros(NUM_CUBES, bool)
        left = np.zeros(NUM_CUBES, bool)
        right = np.zeros(NUM_CUBES, bool)
        cubes = np.zeros((NUM_CUBES, NUM_CUBES), bool)
        g1 = d.contact.geom1[: d.ncon]
        g2 = d.contact.geom2[: d.ncon]
        for a, b in zip(g1, g2):
            for x, y in ((a, b), (b, a)):
                ci = self.geom_cube[x]
                if ci < 0:
                    continue
                cj = self.geom_cube[y]
                if cj >= 0 and cj != ci:
                    cubes[ci, cj] = cubes[cj, ci] = True
                if self.geom_gripper[y]:
                    grip[ci] = True
                left[ci] |= self.geom_left_pad[y]
                right[ci] |= self.geom_right_pad[y]
        cube_pos = np.stack([qpos[a: a + 3] for a in self.cube_qadr])
        cube_yaw = np.array([quat_yaw(qpos[a + 3: a + 7]) for a in self.cube_qadr])
        return {
            "gripper_pos": d.site_xpos[self.pinch_site].astype(np.float32),
            "gripper_opening": np.float32(1.0 - np.clip(qpos[self.opening_qadr] / 0.8, 0.0, 1.0)),
            "cube_pos": cube_pos.astype(np.float32),
            "cube_yaw": cube_yaw.astype(np.float32),
            "grasped": left & right,
            "gripper_touching": grip,
            "cube_touching": cubes,
            "qpos": np.array(qpos, np.float64),
            "qvel": np.array(qvel, np.float64),
            "pad_touching": left | right,
        }


def quat_yaw(wxyz: np.ndarray) -> float:
    """Yaw (rotation about world z) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = wxyz
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def compute_states(model: Any, qpos: np.ndarray, qvel: np.ndarray,
                   contacts: ContactModel | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Stacked privileged states for ``qpos`` (T+1, nq) / ``qvel`` (T+1, nv).

    Returns ``(states, pad_touching)``: the stored schema (module docstring) and the (T+1, 4)
    pad-contact flags used by the success checks.
    """
    cm = contacts or ContactModel(model)
    steps = [cm.step_state(q, v) for q, v in zip(np.atleast_2d(qpos), np.atleast_2d(qvel))]
    states = {k: np.stack([s[k] for s in steps]) for k in STATE_KEYS}
    pads = np.stack([s["pad_touching"] for s in steps])
    return states, pads


def on_top(cube_pos: np.ndarray, cube_touching: np.ndarray, i: int, j: int) -> bool:
    """Cube i rests on cube j: touching, i higher by > 0.03 m, centres within 0.03 m in xy."""
    dz = float(cube_pos[i, 2] - cube_pos[j, 2])
    dxy = float(np.linalg.norm(cube_pos[i, :2] - cube_pos[j, :2]))
    return bool(cube_touching[i, j]) and dz > ON_TOP_MIN_DZ and dxy < ON_TOP_MAX_XY


def task_success(task: Task, cube_pos: np.ndarray, cube_touching: np.ndarray, pad_touching: np.ndarray) -> bool:
    """Success of ``task`` at one step (no T axis).

    reach A: a gripper pad touches A. stack A on B: A and B touch, A is higher by > 0.015 m and
    no pad touches A (released).
    """
    a = task.cube
    if task.kind == "reach":
        return bool(pad_touching[a])
    b = task.base
    assert b is not None
    return bool(cube_touching[a, b]) and float(cube_pos[a, 2] - cube_pos[b, 2]) > STACK_MIN_DZ and not bool(pad_touching[a])


def success_per_step(task: Task | None, states: dict[str, np.ndarray], pads: np.ndarray) -> np.ndarray:
    """(T+1,) bool success flags (all False without a task)."""
    n = len(states["cube_pos"])
    if task is None:
        return np.zeros(n, bool)
    return np.array([task_success(task, states["cube_pos"][t], states["cube_touching"][t], pads[t]) for t in range(n)])
