"""The attention figure (the paper's): the camera image with each object's attention map over it,
one column per object, the top row now and the bottom row after the actions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from swmctl.model.attention import AttentionMaps
from swmctl.report.mpl import new_figure, png_bytes
from swmctl.utils.io import write_bytes_atomic

# an object's map in its own colour where its name has one, so panels read at a glance
CMAPS = {"red": "Reds", "blue": "Blues", "green": "Greens", "yellow": "YlOrBr", "purple": "Purples"}
OTHER_CMAPS = ("spring", "cool", "Oranges", "PuRd")


def cmap_for(name: str, k: int) -> str:
    word = next((w for w in name.split() if w in CMAPS), None)
    return CMAPS[word] if word else OTHER_CMAPS[k % len(OTHER_CMAPS)]


def upsample(m: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """A feature-map-sized map (h, w) at image size, corners aligned (as the positions are)."""
    t = torch.from_numpy(np.ascontiguousarray(m, np.float32))[None, None]
    return F.interpolate(t, size=size, mode="bilinear", align_corners=True)[0, 0].numpy()


def to_pixels(pos: np.ndarray, size: tuple[int, int]) -> tuple[float, float]:
    """Normalised (row, col) in [-1, 1] -> image (x, y) in pixels."""
    h, w = size
    return (float(pos[1]) + 1) / 2 * (w - 1), (float(pos[0]) + 1) / 2 * (h - 1)


def attention_png(image: np.ndarray, maps: AttentionMaps) -> bytes:
    """The figure as PNG bytes; ``image`` (H, W, 3) uint8 is the frame the model was asked about."""
    from matplotlib import colormaps

    size = image.shape[:2]
    n = len(maps.objects)
    aspect = size[1] / size[0]
    fig = new_figure(2.6 * aspect * n + 0.6, 2 * 2.6 + 0.8)
    axes = fig.subplots(2, n, squeeze=False)
    for k, obj in enumerate(maps.objects):
        cmap = colormaps[cmap_for(obj.name, k)]
        for row, (m, pos) in enumerate(((obj.now, obj.pos_now), (obj.after, obj.pos_after))):
            ax = axes[row, k]
            up = upsample(m, size)
            v = up / max(float(up.max()), 1e-12)
            overlay = cmap(0.35 + 0.65 * v)  # the colormap's pale end is invisible over the image
            overlay[..., 3] = 0.85 * v
            ax.imshow(image)
            ax.imshow(overlay)
            x, y = to_pixels(pos, size)
            ax.plot([x], [y], marker="+", color="white", ms=12, mew=2)
            if row == 1:
                x0, y0 = to_pixels(obj.pos_now, size)
                ax.annotate("", xy=(x, y), xytext=(x0, y0), arrowprops={"arrowstyle": "->", "color": "white"})
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(obj.name, fontsize=11)
            if k == 0:
                ax.set_ylabel("now" if row == 0 else f"after {maps.horizon} actions", fontsize=11)
    fig.suptitle("; ".join(maps.questions), fontsize=10)
    return png_bytes(fig)


def save_attention(path: str | Path, image: np.ndarray, maps: AttentionMaps) -> Path:
    """Write the figure to ``path`` (PNG) atomically."""
    write_bytes_atomic(path, attention_png(image, maps))
    return Path(path)
