"""A small DIAMOND-style pixel U-Net: residual blocks whose GroupNorms are modulated (scale and
shift) by the sum of a diffusion-step embedding and an action-chunk embedding; no attention."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from swmctl.avd.config import AVDConfig
from swmctl.policies.networks import SinusoidalPosEmb


class AdaGroupNorm(nn.Module):
    """GroupNorm without its own affine; scale and shift come from the conditioning vector."""

    def __init__(self, channels: int, groups: int, cond_dim: int):
        super().__init__()
        self.norm = nn.GroupNorm(groups, channels, affine=False)
        self.proj = nn.Linear(cond_dim, 2 * channels)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, shift = self.proj(cond)[:, :, None, None].chunk(2, dim=1)
        return self.norm(x) * (1 + scale) + shift


class ResBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, groups: int, cond_dim: int):
        super().__init__()
        self.norm1 = AdaGroupNorm(c_in, groups, cond_dim)
        self.conv1 = nn.Conv2d(c_in, c_out, 3, padding=1)
        self.norm2 = AdaGroupNorm(c_out, groups, cond_dim)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1)
        nn.init.zeros_(self.conv2.weight)  # each block starts as the identity (DIAMOND / ADM practice)
        nn.init.zeros_(self.conv2.bias)
        self.skip: nn.Module = nn.Conv2d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        y = self.conv1(F.silu(self.norm1(x, cond)))
        y = self.conv2(F.silu(self.norm2(y, cond)))
        return y + self.skip(x)


class AVDUNet(nn.Module):
    """eps(noisy next frame, step, current frame, normalised chunk): (B, 3, h, w) -> (B, 3, h, w)."""

    def __init__(self, cfg: AVDConfig):
        super().__init__()
        ch, g, e = tuple(cfg.channels), cfg.groups, cfg.embed_dim
        self.step_embed = nn.Sequential(SinusoidalPosEmb(e), nn.Linear(e, e), nn.SiLU(), nn.Linear(e, e))
        self.action_embed = nn.Sequential(nn.Linear(cfg.chunk * cfg.action_dim, e), nn.SiLU(), nn.Linear(e, e))
        self.conv_in = nn.Conv2d(6, ch[0], 3, padding=1)  # the noisy target and the conditioning frame
        self.down = nn.ModuleList()
        self.downsample = nn.ModuleList()
        c = ch[0]
        for i, co in enumerate(ch):
            self.down.append(nn.ModuleList([ResBlock(c if j == 0 else co, co, g, e) for j in range(cfg.blocks)]))
            c = co
            self.downsample.append(nn.Conv2d(c, c, 3, 2, 1) if i < len(ch) - 1 else nn.Identity())
        self.mid = nn.ModuleList([ResBlock(c, c, g, e) for _ in range(cfg.blocks)])
        self.up = nn.ModuleList()
        self.upsample = nn.ModuleList()
        for i, co in reversed(list(enumerate(ch))):
            self.up.append(nn.ModuleList([ResBlock((c if j == 0 else co) + (co if j == 0 else 0), co, g, e)
                                          for j in range(cfg.blocks)]))
            c = co
            self.upsample.append(nn.Upsample(scale_factor=2, mode="nearest") if i > 0 else nn.Identity())
        self.out = nn.Sequential(nn.GroupNorm(g, c), nn.SiLU(), nn.Conv2d(c, 3, 3, padding=1))

    def forward(self, noisy: torch.Tensor, timestep: torch.Tensor, context: torch.Tensor,
                actions: torch.Tensor) -> torch.Tensor:
        b = len(noisy)
        t = timestep.expand(b) if timestep.ndim == 0 else timestep
        cond = self.step_embed(t) + self.action_embed(actions.flatten(1))
        x = self.conv_in(torch.cat([noisy, context], 1))
        skips = []
        for blocks, down in zip(self.down, self.downsample):
            for blk in blocks:
                x = blk(x, cond)
            skips.append(x)
            x = down(x)
        for blk in self.mid:
            x = blk(x, cond)
        for blocks, up in zip(self.up, self.upsample):
            x = torch.cat([x, skips.pop()], 1)
            for blk in blocks:
                x = blk(x, cond)
            x = up(x)
        return self.out(x)
