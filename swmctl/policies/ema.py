"""Exponential moving average of a model's weights, with diffusion policy's warm-up schedule.

decay(step) = clamp(1 - (1 + step) ** -power, 0, max_decay): early in training the average
follows the weights closely, later it averages over ever longer stretches (power 0.75 reaches
0.999 after ~10k steps). Our own ~30 lines rather than diffusers' EMAModel, so that its whole
state is one plain state dict of tensors that safetensors can hold.
"""

from __future__ import annotations

import copy

import torch
import torch.nn as nn


class EMA:
    def __init__(self, model: nn.Module, power: float = 0.75, max_decay: float = 0.9999):
        self.model = copy.deepcopy(model).eval().requires_grad_(False)
        self.power, self.max_decay = float(power), float(max_decay)
        self.step = 0

    def decay(self, step: int) -> float:
        return min(self.max_decay, max(0.0, 1.0 - (1.0 + step) ** -self.power))

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        d = self.decay(self.step)
        for ema_p, p in zip(self.model.parameters(), model.parameters()):
            ema_p.lerp_(p.detach(), 1.0 - d)
        for ema_b, b in zip(self.model.buffers(), model.buffers()):
            ema_b.copy_(b)
        self.step += 1
