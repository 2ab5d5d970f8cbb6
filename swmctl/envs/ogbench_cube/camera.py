"""Projection of world points into the ``front_pixels`` camera image (training-time targets)."""

from __future__ import annotations

from typing import Any

import numpy as np

from swmctl.envs.ogbench_cube.env import CAMERA, IMAGE_SIZE


def project(model: Any, data: Any, points: np.ndarray, size: int = IMAGE_SIZE, camera: str = CAMERA) -> np.ndarray:
    """(row, col) pixel coordinates (..., 2) of world points (..., 3) after ``mj_forward``.

    MuJoCo cameras look along their -z axis with +y up; the image is square (fovy both ways).
    """
    c = model.camera(camera).id
    rel = (np.asarray(points, np.float64) - data.cam_xpos[c]) @ data.cam_xmat[c].reshape(3, 3)
    f = 0.5 * size / np.tan(np.deg2rad(model.cam_fovy[c]) / 2)
    depth = -rel[..., 2]
    return np.stack([size / 2 - f * rel[..., 1] / depth, size / 2 + f * rel[..., 0] / depth], -1)


_FIXED: list[tuple[Any, Any]] = []


def image_positions(states: dict[str, np.ndarray], size: int = IMAGE_SIZE) -> np.ndarray:
    """Normalised (row, col) in [-1, 1] of each cube's top face and of the gripper: (T+1, 5, 2).

    The front camera is fixed in the world, so one forward pass of the state model serves every
    frame.
    """
    if not _FIXED:
        from swmctl.envs.ogbench_cube.gl import import_mujoco
        from swmctl.envs.ogbench_cube.world import _sim_env

        mujoco = import_mujoco()
        env = _sim_env()
        if env._model is None:  # the model is compiled on the first reset
            env.reset(seed=0)
        data = mujoco.MjData(env._model)
        mujoco.mj_forward(env._model, data)
        _FIXED.append((env._model, data))
    model, data = _FIXED[0]
    cubes = np.asarray(states["cube_pos"], np.float64) + (0.0, 0.0, 0.02)  # the visible top face
    points = np.concatenate([cubes, np.asarray(states["gripper_pos"], np.float64)[:, None]], 1)
    return (project(model, data, points, size) / size * 2 - 1).astype(np.float32)
