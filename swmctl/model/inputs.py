"""Loaders of the user's inputs to ``ask`` and ``plan``: a camera image and an actions file.

Images must be RGB. Grayscale (L), palette (P) and RGBA / LA images are converted to RGB with a
note on stderr (the alpha channel is dropped, not blended); other modes (16-bit, CMYK, ...) are
refused. Actions are a ``.npy`` array of shape (T, action_dim) of finite numbers, never unpickled;
:func:`check_action_bounds` then checks them against the model's action bounds.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from swmctl.errors import SwmctlError

CONVERTED_MODES = ("L", "P", "RGBA", "LA", "PA")
BOUND_SLACK = 1e-6  # float32 round-off of actions saved at the bounds


def load_image(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            mode = im.mode
            if mode != "RGB" and mode not in CONVERTED_MODES:
                raise SwmctlError(f"image {path} has mode {mode}; give an RGB (or grayscale / RGBA) PNG")
            if mode != "RGB":
                sys.stderr.write(f"note: image {path} is {mode}, converted to RGB"
                                 f"{' (alpha dropped)' if 'A' in mode else ''}\n")
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except FileNotFoundError:
        raise SwmctlError(f"no such image: {path}") from None
    except IsADirectoryError:
        raise SwmctlError(f"image {path} is a folder, not a file") from None
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise SwmctlError(f"cannot read image {path}: {e}") from None


def load_actions(path: Path | None) -> np.ndarray | None:
    """``path``'s (T, action_dim) float32 actions, or None without a path."""
    if path is None:
        return None
    path = Path(path)
    if path.is_dir():
        raise SwmctlError(f"actions file {path} is a folder")
    try:
        a = np.load(path, allow_pickle=False)  # never unpickle
    except FileNotFoundError:
        raise SwmctlError(f"no such actions file: {path}") from None
    except (ValueError, OSError, EOFError) as e:
        why = "not a .npy array file" if "pickle" in str(e) else str(e).splitlines()[0][:160]
        raise SwmctlError(f"cannot read actions {path} (a .npy array of shape (T, action_dim)): {why}") from None
    if not isinstance(a, np.ndarray):  # an .npz archive
        a.close()
        raise SwmctlError(f"actions {path} is an .npz archive; give one .npy array of shape (T, action_dim)")
    if a.dtype.kind not in "fiu":
        raise SwmctlError(f"actions in {path} must be numbers, got dtype {a.dtype}")
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise SwmctlError(f"actions in {path} must have shape (T, action_dim) with T >= 1, got {a.shape}")
    if not np.isfinite(a).all():
        raise SwmctlError(f"actions in {path} contain NaN or infinite values")
    return a.astype(np.float32)


def check_action_bounds(actions: np.ndarray | None, low: tuple[float, ...], high: tuple[float, ...],
                        path: Path | None) -> None:
    """Actions outside the model's bounds were never seen in training: refuse them."""
    if actions is None:
        return
    lo, hi = np.asarray(low, np.float64), np.asarray(high, np.float64)
    if actions.shape[1] != len(lo):
        raise SwmctlError(f"actions in {path} have {actions.shape[1]} dimensions, the model takes {len(lo)}")
    slack = BOUND_SLACK * np.maximum(1.0, np.abs(hi - lo))
    if (actions < lo - slack).any() or (actions > hi + slack).any():
        raise SwmctlError(f"actions in {path} leave the model's action bounds [{lo.min():g}, {hi.max():g}] "
                          f"(min {actions.min():g}, max {actions.max():g})")
