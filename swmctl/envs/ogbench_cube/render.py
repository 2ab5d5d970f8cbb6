"""Frames from saved physics states, in a visual env cached per process.

Rendering dominates collection (0.2-0.45 s per frame with OGBench's defaults on llvmpipe), so
episodes are simulated in the cheap state env and rendered afterwards: ``set qpos/qvel ->
mj_forward -> render`` in a visual env of the same model. The fast mode (default) also

- turns shadows off (a 4096-px shadow map per frame), and
- moves the UR5e arm-link geoms (~394k vertices of meshes) to a hidden geom group. OGBench's
  visual env already draws the arm at 10% opacity; the gripper (and its pads) and the cubes stay
  visible, which is all the model must see.
- renders without multisampling (``offsamples=0``; OGBench uses 4x MSAA): on llvmpipe this
  cuts a frame from ~48 to ~17 ms; edges are slightly jaggier, objects and colours unchanged.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from swmctl.envs.ogbench_cube.env import CAMERA, IMAGE_SIZE, make_cube_env
from swmctl.envs.ogbench_cube.floor import DEFAULT_FLOOR, OOD_FLOOR, FloorColours, recolour_checker
from swmctl.envs.ogbench_cube.gl import gl_errors, import_mujoco

HIDDEN_GROUP = 5
ARM_PREFIX = "ur5e/"
GRIPPER_PREFIX = "ur5e/robotiq/"


class FrameRenderer:
    """Renders (H, W, 3) uint8 frames of saved states from the ``front_pixels`` camera."""

    def __init__(self, ood: bool = False, fast: bool = True, size: int = IMAGE_SIZE) -> None:
        mujoco = import_mujoco()
        self.mujoco = mujoco
        self.ood, self.fast, self.size = bool(ood), bool(fast), int(size)
        t0 = time.perf_counter()
        self.env = make_cube_env(ob_type="pixels", ood=ood, size=size)
        with gl_errors():
            self.env.reset(seed=0)  # compiles the model, applies the cube colours, renders once
        self.model = self.env._model
        self.data = mujoco.MjData(self.model)
        self.option = mujoco.MjvOption()
        if fast:
            self.model.light_castshadow[:] = 0
            names = [self.model.body(b).name for b in range(self.model.nbody)]
            for g in range(self.model.ngeom):
                body = names[self.model.geom_bodyid[g]]
                if body.startswith(ARM_PREFIX) and not body.startswith(GRIPPER_PREFIX):
                    self.model.geom_group[g] = HIDDEN_GROUP
            self.option.geomgroup[HIDDEN_GROUP] = 0
            self.model.vis.quality.offsamples = 0
        with gl_errors():
            self.renderer = mujoco.Renderer(self.model, height=size, width=size)
        self._tex = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_TEXTURE, "grid")
        adr, h, w = self.model.tex_adr[self._tex], self.model.tex_height[self._tex], self.model.tex_width[self._tex]
        self._tex_slice = slice(adr, adr + h * w * 3)
        self._tex_shape = (h, w, 3)
        self._base_floor = OOD_FLOOR if ood else DEFAULT_FLOOR
        self._base_texture = self._texture().copy()
        self.floor: FloorColours = self._base_floor
        self.setup_s = time.perf_counter() - t0

    def _texture(self) -> np.ndarray:
        return self.model.tex_data[self._tex_slice].reshape(self._tex_shape)

    def set_floor(self, colours: FloorColours | None) -> None:
        """Render on a floor of these two checker colours from now on (None: the variant's own)."""
        colours = self._base_floor if colours is None else colours
        if colours == self.floor:
            return
        texture = self._base_texture if colours == self._base_floor else \
            recolour_checker(self._base_texture, self._base_floor, colours)
        self.model.tex_data[self._tex_slice] = texture.reshape(-1)
        with gl_errors():  # the texture lives on the GPU side too: upload the new one
            self.renderer._gl_context.make_current()
            self.mujoco.mjr_uploadTexture(self.model, self.renderer._mjr_context, self._tex)
        self.floor = colours

    def render(self, qpos: np.ndarray, qvel: np.ndarray | None = None) -> np.ndarray:
        d = self.data
        d.qpos[:] = qpos
        d.qvel[:] = 0.0 if qvel is None else qvel
        self.mujoco.mj_forward(self.model, d)
        self.renderer.update_scene(d, camera=CAMERA, scene_option=self.option)
        return self.renderer.render().copy()

    def render_many(self, qpos: np.ndarray, qvel: np.ndarray, floor: FloorColours | None = None) -> np.ndarray:
        """Frames of the states; on ``floor`` when given (the renderer goes back to its own after)."""
        self.set_floor(floor)
        try:
            return np.stack([self.render(q, v) for q, v in zip(qpos, qvel)])
        finally:
            self.set_floor(None)

    def close(self) -> None:
        self.renderer.close()


_CACHE: dict[tuple[bool, bool, int], FrameRenderer] = {}


def get_renderer(ood: bool = False, fast: bool = True, size: int = IMAGE_SIZE) -> FrameRenderer:
    """The process's cached renderer for this variant (creating one costs 5-12 s)."""
    key = (bool(ood), bool(fast), int(size))
    r = _CACHE.get(key)
    if r is None:
        r = _CACHE[key] = FrameRenderer(ood=ood, fast=fast, size=size)
    return r


def render_states(states: dict[str, Any], ood: bool = False, fast: bool = True, size: int = IMAGE_SIZE,
                  floor: FloorColours | None = None) -> np.ndarray:
    """Re-render an episode's frames from its stored ``qpos``/``qvel`` (on ``floor`` when given)."""
    return get_renderer(ood, fast, size).render_many(states["qpos"], states["qvel"], floor=floor)
