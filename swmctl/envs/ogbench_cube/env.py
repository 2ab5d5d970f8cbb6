"""OGBench's four-cube environment configured for swmctl (10 Hz, fixed cube identities).

Choices, and why:

- ``cube-quadruple-v0``'s ``CubeEnv(env_type="quadruple")``: the paper's four cubes.
- 10 Hz control by ``control_timestep=0.1`` = 50 physics steps of 2 ms per action (OGBench's
  default is 0.05 s = 25 steps). One IK solve per action, the action scale is unchanged (an
  action still moves the pinch target by at most 5 cm), and OGBench's oracles read the control
  timestep from the env, so they adapt.
- ``mode="data_collection"``: random arm pose and cube placement per seed, and the targets that
  OGBench's oracles read. Cubes are re-placed at least ``MIN_CUBE_GAP`` apart so no cube starts
  on or in another one (OGBench samples them independently).
- ``visualize_info=False``: no translucent goal cubes and no success recolouring in frames.
- Cube colours red, blue, yellow, green for cubes 0..3 (OGBench's third cube is orange).
- OOD: the floor's checker texture (the only background in view) recoloured to warm browns.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from swmctl.envs.ogbench_cube.floor import OOD_FLOOR
from swmctl.envs.ogbench_cube.gl import import_mujoco, import_ogbench_cube_env
from swmctl.envs.ogbench_cube.tasks import CUBE_NAMES

ENV_ID = "cube-quadruple-v0"
PHYSICS_TIMESTEP = 0.002
CONTROL_TIMESTEP = 0.1  # 10 Hz: 50 physics steps per action
IMAGE_SIZE = 224
CAMERA = "front_pixels"
NUM_CUBES = 4
MIN_CUBE_GAP = 0.07  # m between cube centres at reset (cube side 0.04, diagonal 0.057)


@lru_cache(maxsize=1)
def cube_env_class() -> type:
    """The swmctl subclass of OGBench's CubeEnv (defined lazily: it imports MuJoCo)."""
    mujoco = import_mujoco()
    CubeEnv = import_ogbench_cube_env()
    from ogbench.manipspace import lie

    class SwmCubeEnv(CubeEnv):
        """CubeEnv with fixed colours, separated cubes at reset and an optional OOD floor."""

        def __init__(self, ood: bool = False, **kwargs: Any) -> None:
            self._swm_ood = bool(ood)
            super().__init__(env_type="quadruple", permute_blocks=False, **kwargs)
            self._cube_colors = self._cube_colors.copy()
            for i, name in enumerate(CUBE_NAMES):
                self._cube_colors[i] = self._colors[name]

        def build_mjcf_model(self):  # noqa: ANN201 (dm_control type)
            arena = super().build_mjcf_model()
            if self._swm_ood:
                tex = arena.find("texture", "grid")
                tex.rgb1, tex.rgb2 = OOD_FLOOR
            return arena

        def initialize_episode(self) -> None:
            super().initialize_episode()
            if self._mode != "data_collection":
                return
            # Re-place the cubes on a free layout (rejection sampling from the env's own RNG,
            # so placement is a pure function of the reset seed).
            lo, hi = self._object_sampling_bounds
            xys: list[np.ndarray] = []
            while len(xys) < self._num_cubes:
                xy = self.np_random.uniform(lo, hi)
                if all(np.linalg.norm(xy - o) >= MIN_CUBE_GAP for o in xys):
                    xys.append(xy)
            for i, xy in enumerate(xys):
                yaw = self.np_random.uniform(0, 2 * np.pi)
                self._data.joint(f"object_joint_{i}").qpos[:3] = (*xy, 0.02)
                self._data.joint(f"object_joint_{i}").qpos[3:] = lie.SO3.from_z_radians(yaw).wxyz
                self._data.joint(f"object_joint_{i}").qvel[:] = 0.0
            mujoco.mj_forward(self._model, self._data)
            self.set_new_target(return_info=False)
            self.pre_step()
            self.post_step()

    return SwmCubeEnv


def make_cube_env(ob_type: str = "states", ood: bool = False, size: int = IMAGE_SIZE) -> Any:
    """A bare (unwrapped) swmctl cube env; ``ob_type="pixels"`` gives OGBench's visual variant."""
    cls = cube_env_class()
    return cls(ood=ood, ob_type=ob_type, mode="data_collection", visualize_info=False, terminate_at_goal=False,
               physics_timestep=PHYSICS_TIMESTEP, control_timestep=CONTROL_TIMESTEP, width=size, height=size)
