"""Coordinate channels for convolutional encoders (the world model's and the base policies')."""

from __future__ import annotations

import torch


def with_coordinates(x: torch.Tensor) -> torch.Tensor:
    """(B, C, h, w) -> (B, C + 2, h, w): two channels of the row and column position in [-1, 1],
    so that convolutions see absolute position."""
    b, _, h, w = x.shape
    ys = torch.linspace(-1, 1, h, device=x.device, dtype=x.dtype).view(1, 1, h, 1).expand(b, 1, h, w)
    xs = torch.linspace(-1, 1, w, device=x.device, dtype=x.dtype).view(1, 1, 1, w).expand(b, 1, h, w)
    return torch.cat([x, ys, xs], 1)
