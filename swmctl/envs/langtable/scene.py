"""The LangTable pybullet scene: a plane, a visual board, 8 prism blocks and a driven peg.

Physics and camera follow the public Language-Table environment (see
shared/reference/langtable.md): 10 Hz control = 24 substeps at 240 Hz, a peg of radius 12.7 mm
held ~8 mm above the table by a fixed constraint whose pivot is interpolated over the substeps
(never teleported, which would let it penetrate and flip blocks), TinyRenderer at 320x180.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from swmctl.envs.langtable import blocks as B
from swmctl.utils.quiet import quiet_stderr

with quiet_stderr():  # pybullet prints its build time on import
    import pybullet as pb

# Workspace (metres). "up" in the image is -x, "left" is -y.
X_MIN, X_MAX = 0.15, 0.60
Y_MIN, Y_MAX = -0.3048, 0.3048
SPAWN_MARGIN = 0.08
BOARD_CENTRE = (0.35, 0.0)
BOARD_SIZE = (0.4572, 0.6096)
BOARD_RGBA = (0.2, 0.2, 0.2, 1.0)

PEG_RADIUS = 0.0127
PEG_LENGTH = 0.05
PEG_Z = 0.008 + PEG_LENGTH / 2  # bottom ~8 mm above the table
PEG_MASS = 1.0
PEG_MAX_FORCE = 100.0

SUBSTEPS = 24
PHYSICS_HZ = 240.0
SOLVER_ITERATIONS = 50
SETTLE_SUBSTEPS = 200

IMAGE_H, IMAGE_W = 180, 320
CAMERA_EYE = (0.75, 0.0, 0.5)
CAMERA_TARGET = (0.387, 0.0, 0.0)
CAMERA_UP = (-0.809, 0.0, 0.588)
CAMERA_FOV = 38.61


def camera_matrix(image_w: int = IMAGE_W, image_h: int = IMAGE_H) -> np.ndarray:
    """The 4x4 world -> clip matrix of the LangTable camera (projection @ view)."""
    view = np.asarray(pb.computeViewMatrix(CAMERA_EYE, CAMERA_TARGET, CAMERA_UP)).reshape(4, 4).T
    proj = np.asarray(pb.computeProjectionMatrixFOV(CAMERA_FOV, image_w / image_h, 0.01, 10.0)).reshape(4, 4).T
    return proj @ view


def world_to_pixel(xyz: np.ndarray, image_w: int = IMAGE_W, image_h: int = IMAGE_H) -> np.ndarray:
    """Project world points (..., 3) to (column, row) pixel coordinates (..., 2) of the camera image."""
    xyz = np.asarray(xyz, dtype=np.float64)
    hom = np.concatenate([xyz, np.ones(xyz.shape[:-1] + (1,))], -1)
    clip = hom @ camera_matrix(image_w, image_h).T
    ndc = clip[..., :2] / clip[..., 3:4]
    col = (ndc[..., 0] + 1) / 2 * image_w
    row = (1 - ndc[..., 1]) / 2 * image_h
    return np.stack([col, row], -1)


@dataclass
class SceneTimers:
    physics: float = 0.0
    render: float = 0.0


class Scene:
    """Owns one pybullet DIRECT client. ``build`` wipes it and creates a fresh world."""

    def __init__(self, image_size: tuple[int, int] = (IMAGE_H, IMAGE_W)):
        self.client = pb.connect(pb.DIRECT)
        self.image_h, self.image_w = image_size
        self.view = pb.computeViewMatrix(CAMERA_EYE, CAMERA_TARGET, CAMERA_UP)
        self.proj = pb.computeProjectionMatrixFOV(CAMERA_FOV, self.image_w / self.image_h, 0.01, 10.0)
        self.timers = SceneTimers()
        self.block_names: tuple[str, ...] = ()
        self.block_ids: list[int] = []
        self.peg = -1
        self._constraint = -1
        self.target = np.zeros(2)

    # -- building ---------------------------------------------------------------------------
    def build(self, block_names: tuple[str, ...], block_xy: np.ndarray, block_yaw: np.ndarray, peg_xy: np.ndarray) -> None:
        """Reset the simulation to the given layout, then let it settle."""
        c = self.client
        # A full reset (not body removal) keeps episodes bit-identical whatever ran before.
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=1.0 / PHYSICS_HZ, numSolverIterations=SOLVER_ITERATIONS,
                                     physicsClientId=c)
        plane = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c), -1,
                                   physicsClientId=c)
        # TinyRenderer draws a collision-only plane with a default texture: hide it (and save
        # half the render time); the board quad is the only floor drawn.
        pb.changeVisualShape(plane, -1, rgbaColor=[0, 0, 0, 0], physicsClientId=c)
        pb.changeDynamics(plane, -1, lateralFriction=1.0, physicsClientId=c)
        board = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[BOARD_SIZE[0] / 2, BOARD_SIZE[1] / 2, 0.0005],
                                     rgbaColor=BOARD_RGBA, physicsClientId=c)
        pb.createMultiBody(0, -1, board, basePosition=[BOARD_CENTRE[0], BOARD_CENTRE[1], -0.0004], physicsClientId=c)

        self.block_names = tuple(block_names)
        self.block_ids = []
        shape_cache: dict[tuple[str, str], tuple[int, int]] = {}
        for name, (x, y), yaw in zip(block_names, block_xy, block_yaw):
            key = (B.shape_of(name), B.color_of(name))
            if key not in shape_cache:
                shape_cache[key] = self._block_shapes(*key)
            col, vis = shape_cache[key]
            bid = pb.createMultiBody(0.01, col, vis, basePosition=[float(x), float(y), B.BLOCK_HEIGHT / 2 + 1e-4],
                                     baseOrientation=pb.getQuaternionFromEuler([0, 0, float(yaw)]), physicsClientId=c)
            pb.changeDynamics(bid, -1, lateralFriction=0.5, rollingFriction=1e-4, restitution=0.0, physicsClientId=c)
            self.block_ids.append(bid)

        peg_col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=PEG_RADIUS, height=PEG_LENGTH, physicsClientId=c)
        peg_vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=PEG_RADIUS, length=PEG_LENGTH,
                                       rgbaColor=[0.85, 0.85, 0.85, 1], physicsClientId=c)
        self.target = np.asarray(peg_xy, dtype=np.float64).copy()
        self.peg = pb.createMultiBody(PEG_MASS, peg_col, peg_vis, basePosition=[*self.target, PEG_Z], physicsClientId=c)
        pb.changeDynamics(self.peg, -1, lateralFriction=0.5, restitution=0.0, physicsClientId=c)
        self._constraint = pb.createConstraint(self.peg, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                               [*self.target, PEG_Z], physicsClientId=c)
        pb.changeConstraint(self._constraint, maxForce=PEG_MAX_FORCE, physicsClientId=c)
        for _ in range(SETTLE_SUBSTEPS):
            pb.stepSimulation(physicsClientId=c)

    def _block_shapes(self, shape: str, color: str) -> tuple[int, int]:
        c = self.client
        h = B.BLOCK_HEIGHT / 2
        hull = [[x, y, z] for z in (-h, h) for x, y in B.footprint(shape)]
        col = pb.createCollisionShape(pb.GEOM_MESH, vertices=hull, physicsClientId=c)
        verts, idx = B.visual_mesh(shape)
        vis = pb.createVisualShape(pb.GEOM_MESH, vertices=verts, indices=idx, rgbaColor=[*B.COLORS[color], 1.0],
                                   physicsClientId=c)
        return col, vis

    # -- stepping ---------------------------------------------------------------------------
    def step(self, delta_xy: np.ndarray) -> None:
        """Move the peg target by ``delta_xy`` (clipped to the workspace) over one control step."""
        t0 = time.perf_counter()
        start = self.target.copy()
        self.target = np.clip(start + delta_xy, [X_MIN, Y_MIN], [X_MAX, Y_MAX])
        c = self.client
        for k in range(1, SUBSTEPS + 1):
            p = start + (self.target - start) * (k / SUBSTEPS)
            pb.changeConstraint(self._constraint, jointChildPivot=[float(p[0]), float(p[1]), PEG_Z],
                                maxForce=PEG_MAX_FORCE, physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)
        self.timers.physics += time.perf_counter() - t0

    # -- counterfactual branches -------------------------------------------------------------
    def save_state(self) -> tuple[int, np.ndarray]:
        """Snapshot the simulation (bodies, velocities, contacts) and the peg target, in memory."""
        return pb.saveState(physicsClientId=self.client), self.target.copy()

    def restore_state(self, snapshot: tuple[int, np.ndarray]) -> None:
        """Return to a :meth:`save_state` snapshot (it stays valid for further restores)."""
        pb.restoreState(stateId=snapshot[0], physicsClientId=self.client)
        self.target = snapshot[1].copy()

    def discard_state(self, snapshot: tuple[int, np.ndarray]) -> None:
        pb.removeState(snapshot[0], physicsClientId=self.client)

    def copy_state_from(self, other: "Scene", path: str) -> None:
        """Make this scene's simulation state that of ``other`` (built with the same bodies).

        Stepping a client and restoring it leaves float-level traces in Bullet's caches (the
        trunk then differs by ~1e-7 m from a run without branches), so branches run in a second
        client that is synced through a .bullet file; the trunk's client is only read. ``path``
        must be new for every call: pybullet caches a loaded file by its name.
        """
        pb.saveBullet(path, physicsClientId=other.client)
        try:
            pb.restoreState(fileName=path, physicsClientId=self.client)
        finally:
            os.unlink(path)
        self.target = other.target.copy()

    # -- reading ----------------------------------------------------------------------------
    def peg_xy(self) -> np.ndarray:
        pos, _ = pb.getBasePositionAndOrientation(self.peg, physicsClientId=self.client)
        return np.array(pos[:2], dtype=np.float32)

    def block_poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(xy (N,2), yaw (N,), z (N,)) of every block."""
        xy = np.empty((len(self.block_ids), 2), np.float32)
        yaw = np.empty(len(self.block_ids), np.float32)
        z = np.empty(len(self.block_ids), np.float32)
        for i, bid in enumerate(self.block_ids):
            pos, quat = pb.getBasePositionAndOrientation(bid, physicsClientId=self.client)
            xy[i] = pos[:2]
            z[i] = pos[2]
            yaw[i] = pb.getEulerFromQuaternion(quat)[2]
        return xy, yaw, z

    def render(self) -> np.ndarray:
        t0 = time.perf_counter()
        _, _, rgba, _, _ = pb.getCameraImage(self.image_w, self.image_h, self.view, self.proj,
                                            renderer=pb.ER_TINY_RENDERER, shadow=0,
                                            flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client)
        img = np.asarray(rgba, dtype=np.uint8).reshape(self.image_h, self.image_w, 4)[..., :3].copy()
        self.timers.render += time.perf_counter() - t0
        return img

    def close(self) -> None:
        if self.client >= 0:
            try:
                pb.disconnect(physicsClientId=self.client)
            except pb.error:
                pass
            self.client = -1
