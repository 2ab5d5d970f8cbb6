"""Floor colours of the OGBench scene: the default, the OOD test floor, and random training floors.

The floor (geom ``floor``, texture ``grid``: a 512x512 checker of two colours with light grid
lines) is the only background in view, and the OOD variant changes only its colour. A world
model trained on one floor reads the new colour as a different scene (docs/world-model.md,
"OGBench in the new background"). ``swmctl collect --env ogbench --random-floor`` renders each
episode on a floor of its own colour instead, a pure function of the episode seed, so the
model can learn that the floor does not matter.

The OOD floor's hue (about 30 deg, warm browns) is held out: random floors never come within
``HELD_OUT_HALF_WIDTH`` deg of it, so an evaluation on ``--ood`` still sees a colour the model
never saw. Saturation and brightness span the default and the OOD floor alike (only the hue is
new at test time).
"""

from __future__ import annotations

import colorsys

import numpy as np

# OGBench's floor texture: rgb1=".08 .11 .16" rgb2=".15 .18 .25" (dark blue-grey checker).
DEFAULT_FLOOR = ((0.08, 0.11, 0.16), (0.15, 0.18, 0.25))
# The OOD background (``--ood``): warm browns.
OOD_FLOOR = ((0.42, 0.28, 0.14), (0.55, 0.38, 0.20))
FLOORS = ("default", "random")

HELD_OUT_HALF_WIDTH = 25.0  # deg of hue on either side of the OOD floor's hue never sampled
SATURATION = (0.0, 0.75)
VALUE = (0.10, 0.50)  # brightness of the darker checker colour
SECOND_VALUE_RATIO = (1.2, 1.6)  # the lighter colour's brightness / the darker one's (default 1.56, OOD 1.31)
_SEED_SALT = 0xF100  # the floor's RNG stream is independent of the episode's other draws

FloorColours = tuple[tuple[float, float, float], tuple[float, float, float]]


def hue_deg(rgb: tuple[float, float, float]) -> float:
    return 360.0 * colorsys.rgb_to_hsv(*rgb)[0]


def held_out_hue() -> float:
    """The OOD floor's hue (deg), the centre of the band that random floors avoid."""
    return hue_deg(OOD_FLOOR[0])


def hue_distance(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def random_floor(seed: int) -> FloorColours:
    """The two checker colours (rgb in [0, 1]) of episode ``seed``'s random floor."""
    rng = np.random.default_rng([_SEED_SALT, int(seed)])
    centre, width = held_out_hue(), HELD_OUT_HALF_WIDTH
    # uniform over the hue circle minus the held-out band
    hue = (centre + width + rng.uniform(0.0, 360.0 - 2 * width)) % 360.0
    sat = rng.uniform(*SATURATION)
    v1 = rng.uniform(*VALUE)
    v2 = min(1.0, v1 * rng.uniform(*SECOND_VALUE_RATIO))
    rgb1 = colorsys.hsv_to_rgb(hue / 360.0, sat, v1)
    rgb2 = colorsys.hsv_to_rgb(hue / 360.0, sat, v2)
    return (tuple(float(x) for x in rgb1), tuple(float(x) for x in rgb2))  # type: ignore[return-value]


def to_uint8(rgb: tuple[float, float, float]) -> np.ndarray:
    """A colour as MuJoCo's builtin textures store it (``int(255 * c)``, checked on the grid)."""
    return np.array([int(255 * c) for c in rgb], np.uint8)


def recolour_checker(texture: np.ndarray, old: FloorColours, new: FloorColours) -> np.ndarray:
    """The (H, W, 3) uint8 checker ``texture`` with its two colours ``old`` replaced by ``new``
    (the grid lines, any other colour, stay)."""
    out = texture.copy()
    for was, now in zip(old, new):
        mask = np.all(texture == to_uint8(was), axis=-1)
        if not mask.any():
            raise ValueError(f"the floor texture has no pixel of colour {to_uint8(was).tolist()}")
        out[mask] = to_uint8(now)
    return out
