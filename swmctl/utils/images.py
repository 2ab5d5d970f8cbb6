"""Frame resizing shared by the world model and the base policies."""

from __future__ import annotations

import numpy as np

from swmctl.errors import SwmctlError


def downsample(frames: np.ndarray, size: tuple[int, int], what: str = "model") -> np.ndarray:
    """Area-average uint8 frames (..., H, W, 3) by an integer factor to ``size`` = (h, w).

    ``what`` names the consumer in the error ("model", "policy") when the factor is not an integer.
    """
    h, w = frames.shape[-3:-1]
    fh, fw = h // size[0], w // size[1]
    if fh < 1 or fw < 1 or fh * size[0] != h or fw * size[1] != w:
        raise SwmctlError(f"image {h}x{w} is not an integer multiple of the {what}'s {size[0]}x{size[1]} input")
    if fh == fw == 1:
        return np.ascontiguousarray(frames)
    x = frames.reshape(*frames.shape[:-3], size[0], fh, size[1], fw, 3).astype(np.uint16)
    return ((x.sum((-4, -2)) + fh * fw // 2) // (fh * fw)).astype(np.uint8)
