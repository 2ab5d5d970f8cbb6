"""A colour prior for the embedded world model: colour words mean their RGB value.

The embedded model is trained from scratch, so a colour word it never saw in training ("purple"
in LangTable's out-of-distribution block set) has no meaning to it. This module gives every
colour word a meaning from a colour table instead of from training (matplotlib's CSS4 named
colours, 148 names, of which the 109 chromatic ones are used):

- **Tokens.** The tokenizer replaces each chromatic colour name by one of ``bins`` hue tokens
  (``hue00`` .. ``hue23``: the name's hue, quantised to 15 degrees) before its word lookup, so
  "purple", "violet" and "magenta" all become ``hue20`` whether or not training ever named them.
- **Query side.** In the learned path every hue token shares one embedding ("a colour"): the
  learned role queries carry the shape and the role, not the hue. A fixed table maps each hue
  token to von Mises weights over the hue bins; a role's colour is its attention-weighted sum
  over the question's tokens (the role attends to its object's words).
- **Image side.** Each pixel's hue and chroma (the colour vector's angle and length in the plane
  orthogonal to grey) give fixed per-bin features, pooled to the feature map. A role's attention
  logit over the map gains ``scale x <role colour, pixel colour>``, one learned scalar shared by
  all hues, so a hue that training never named is found the same way as a trained one.
- **Augmentation.** :func:`rotate_hues` turns a training image's hues and its questions' hue
  tokens by the same angle, so a shape is seen in many hues and the shape queries cannot learn
  "star = green or yellow". The angles are odd multiples of 30 degrees, so the 0/60/120/240 degree
  hues of the training blocks never land on a named colour of the block sets (red 0, yellow 60,
  green 120, blue 240, purple 300): no augmented image shows the out-of-distribution block set.
"""

from __future__ import annotations

import math
import re
from functools import lru_cache

import numpy as np
import torch
import torch.nn.functional as F

BINS = 24  # 15-degree hue bins
WORD_KAPPA = 8.0  # sharpness of a colour word's spread over the bins (neighbour bin: 0.34)
PIXEL_KAPPA = 4.0  # sharpness of a pixel's spread (60 degrees off: 0.14 of the peak)
MIN_CHROMA = 0.15  # colour names greyer than this (white, silver, linen, ...) name no hue
# Augmentation angles: odd multiples of 30 degrees (in bins of 15: 2, 6, 10, 14, 18, 22).
ROTATIONS_DEG = (30, 90, 150, 210, 270, 330)
_SQRT3_2 = math.sqrt(3.0) / 2.0


def hue_token(k: int) -> str:
    return f"hue{k:02d}"


def chroma_plane(rgb: np.ndarray | torch.Tensor):
    """RGB (..., 3) -> the colour's coordinates (a, b) in the plane orthogonal to grey.

    a = r - (g + b) / 2, b = sqrt(3)/2 (g - b): an orthogonal projection (scaled by sqrt(3/2)),
    so its angle is the hue and its length the chroma, and a rotation of RGB about the grey axis
    rotates (a, b) by the same angle.
    """
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return r - (g + b) / 2.0, _SQRT3_2 * (g - b)


@lru_cache(maxsize=1)
def colour_table() -> dict[str, float]:
    """Chromatic CSS4 colour names -> hue in degrees [0, 360)."""
    import matplotlib.colors as mcolors

    out: dict[str, float] = {}
    for name, hexcode in mcolors.CSS4_COLORS.items():
        a, b = chroma_plane(np.asarray(mcolors.to_rgb(hexcode)))
        if math.hypot(a, b) >= MIN_CHROMA:
            out[name] = math.degrees(math.atan2(b, a)) % 360.0
    return out


def hue_bin(degrees: float, bins: int = BINS) -> int:
    return int(round(degrees / (360.0 / bins))) % bins


def colour_words_by_bin(bins: int = BINS) -> dict[int, list[str]]:
    """Hue bin -> the colour names the tokenizer replaces by that bin's token."""
    out: dict[int, list[str]] = {}
    for name, deg in sorted(colour_table().items()):
        out.setdefault(hue_bin(deg, bins), []).append(name)
    return out


def replace_colour_words(text: str, bins: int = BINS) -> str:
    """What the tokenizer's normaliser does, in Python (for tests and messages)."""
    lookup = {n: hue_token(hue_bin(d, bins)) for n, d in colour_table().items()}
    return re.sub(r"[a-z]+", lambda m: lookup.get(m.group(0), m.group(0)), text.lower())


def word_weights(bins: int = BINS, kappa: float = WORD_KAPPA) -> torch.Tensor:
    """(bins, bins): row k is hue token k's von Mises spread over the hue bins (sums to 1)."""
    centres = torch.arange(bins, dtype=torch.float64) * (2 * math.pi / bins)
    w = torch.exp(kappa * (torch.cos(centres[:, None] - centres[None, :]) - 1.0))
    return (w / w.sum(1, keepdim=True)).float()


def pixel_features(images: torch.Tensor, size: tuple[int, int], bins: int = BINS,
                   kappa: float = PIXEL_KAPPA) -> torch.Tensor:
    """Images (B, 3, H, W) in [0, 1] -> fixed hue features (B, bins, h, w) at the feature map's size:
    chroma x a von Mises bump of the pixel's hue around each bin centre, area-averaged."""
    a, b = chroma_plane(images.permute(0, 2, 3, 1))
    chroma = torch.sqrt(a * a + b * b + 1e-12)
    hue = torch.atan2(b, a)
    centres = torch.arange(bins, device=images.device, dtype=images.dtype) * (2 * math.pi / bins)
    feats = chroma[..., None] * torch.exp(kappa * (torch.cos(hue[..., None] - centres) - 1.0))
    return F.adaptive_avg_pool2d(feats.permute(0, 3, 1, 2), size)


def rotation_matrix(degrees: float) -> torch.Tensor:
    """3x3 rotation of RGB about the grey axis (1, 1, 1) by ``degrees`` (Rodrigues)."""
    t = math.radians(degrees)
    k = torch.tensor([1.0, 1.0, 1.0], dtype=torch.float64) / math.sqrt(3.0)
    kx = torch.tensor([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]], dtype=torch.float64)
    r = torch.eye(3, dtype=torch.float64) + math.sin(t) * kx + (1 - math.cos(t)) * (kx @ kx)
    return r.float()


def rotate_hues(pixel_values: torch.Tensor, input_ids: torch.Tensor, image_index: torch.Tensor,
                hue_ids: torch.Tensor, prob: float, generator: np.random.Generator,
                bins: int = BINS) -> tuple[torch.Tensor, torch.Tensor]:
    """The colour-consistent augmentation: with probability ``prob`` per image, turn the image's
    hues by an angle of :data:`ROTATIONS_DEG` and every hue token of its questions by the same
    angle. ``hue_ids`` (bins,) are the tokenizer ids of ``hue00`` .. in order."""
    b = pixel_values.shape[0]
    steps = np.zeros(b, np.int64)
    chosen = generator.random(b) < prob
    steps[chosen] = generator.choice(ROTATIONS_DEG, size=int(chosen.sum()))
    if not chosen.any():
        return pixel_values, input_ids
    images = pixel_values.clone()
    for i in np.flatnonzero(chosen):
        rot = rotation_matrix(float(steps[i])).to(images.dtype)
        images[i] = torch.einsum("ij,jhw->ihw", rot, images[i]).clamp(0.0, 1.0)
    shift = torch.from_numpy(steps // (360 // bins))[image_index.cpu()].to(input_ids.device)  # bins per question
    hue_ids = hue_ids.to(input_ids.device)
    lookup = torch.full((int(max(input_ids.max().item(), hue_ids.max().item())) + 1,), -1, dtype=torch.long,
                        device=input_ids.device)
    lookup[hue_ids] = torch.arange(bins, device=input_ids.device)
    k = lookup[input_ids]
    is_hue = k >= 0
    turned = hue_ids[(k.clamp(min=0) + shift[:, None]) % bins]
    return images, torch.where(is_hue, turned, input_ids)
