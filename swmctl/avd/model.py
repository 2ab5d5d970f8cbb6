"""``AVDModel``: predicts the camera frame after a chunk of actions from the current frame.

Training is DDPM (diffusers' DDPMScheduler, squared-cosine betas, v-prediction by default) on
frames scaled to [-1, 1] at a low resolution, of the change from the current frame (``target:
residual``, the default) or of the future frame itself (``target: frame``); prediction is
deterministic DDIM (eta = 0) with a few steps from noise drawn from the caller's generator, so a
seeded prediction is reproducible.
Actions are scaled from the world's bounds to [-1, 1]. The checkpoint folder holds
``config.json`` (format ``swmctl-avd``), ``model.safetensors`` and a model card.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import torch
import torch.nn.functional as F
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from swmctl.avd.config import AVDConfig
from swmctl.avd.unet import AVDUNet
from swmctl.errors import SwmctlError
from swmctl.model.batching import resize_frames
from swmctl.policies.diffusion import ddim_sample, make_inference_scheduler, make_train_scheduler
from swmctl.utils.io import atomic_dir

FORMAT_NAME = "swmctl-avd"
FORMAT_VERSION = 2  # 2: ``target`` and ``prediction_type``; version 1 diffused the frame itself, epsilon
CONFIG = "config.json"
WEIGHTS = "model.safetensors"
CARD = "README.md"

ModelFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def to_unit(frames: torch.Tensor) -> torch.Tensor:
    """uint8-valued (B, h, w, 3) -> (B, 3, h, w) floats in [-1, 1]."""
    return frames.permute(0, 3, 1, 2).float() / 127.5 - 1.0


def to_uint8(x: torch.Tensor) -> np.ndarray:
    """(B, 3, h, w) in [-1, 1] -> uint8 (B, h, w, 3)."""
    return ((x.clamp(-1, 1) + 1) * 127.5).round().to(torch.uint8).permute(0, 2, 3, 1).cpu().numpy()


class AVDModel:
    def __init__(self, network: AVDUNet, config: AVDConfig, info: Mapping[str, Any] | None = None):
        config.check()
        self.network, self.config, self.info = network, config, dict(info or {})
        # the policy's scheduler factories read only the step counts and the beta schedule
        clip = self.target_range
        self.train_scheduler = make_train_scheduler(config, config.prediction_type, clip)  # type: ignore[arg-type]
        self.inference_scheduler = make_inference_scheduler(config, config.prediction_type, clip)  # type: ignore[arg-type]

    @classmethod
    def build(cls, config: AVDConfig) -> "AVDModel":
        return cls(AVDUNet(config), config)

    @property
    def device(self) -> torch.device:
        return next(self.network.parameters()).device

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.network.parameters())

    # -- inputs ----------------------------------------------------------------------------------
    def small_frames(self, frames: np.ndarray) -> np.ndarray:
        """uint8 camera frames (..., H, W, 3) -> the model's resolution."""
        f = np.asarray(frames)
        h, w = self.config.source_image_size
        if f.dtype != np.uint8 or f.shape[-3:] != (h, w, 3):
            raise SwmctlError(f"frames must be uint8 ({h}, {w}, 3) {self.config.world} camera frames, "
                              f"got {f.dtype} {f.shape[-3:]}")
        return resize_frames(f, tuple(self.config.image_size))

    def normalize_actions(self, actions: torch.Tensor) -> torch.Tensor:
        lo, hi = self.config.action_low, self.config.action_high
        return (actions.float().clamp(lo, hi) - lo) / (hi - lo) * 2 - 1

    def check_actions(self, actions: torch.Tensor) -> None:
        c, a = self.config.chunk, self.config.action_dim
        if actions.ndim != 3 or tuple(actions.shape[1:]) != (c, a):
            raise SwmctlError(f"AVD actions must have shape (N, {c}, {a}), got {tuple(actions.shape)}")
        if not torch.isfinite(actions).all():
            raise SwmctlError("actions contain NaN or infinite values")

    # -- what is diffused ----------------------------------------------------------------------------
    @property
    def target_range(self) -> float:
        """The diffused quantity lies in [-range, range]: the sampler clips there."""
        return float(self.config.residual_gain) if self.config.target == "residual" else 1.0

    def to_target(self, context: torch.Tensor, frame: torch.Tensor) -> torch.Tensor:
        """The diffused quantity for a future ``frame`` given ``context`` (both in [-1, 1])."""
        if self.config.target == "residual":
            return (frame - context) * (self.config.residual_gain / 2)
        return frame

    def from_target(self, context: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """The future frame in [-1, 1] from a sampled diffused quantity ``x``."""
        if self.config.target == "residual":
            return (context + x * (2 / self.config.residual_gain)).clamp(-1, 1)
        return x.clamp(-1, 1)

    # -- training ----------------------------------------------------------------------------------
    def loss(self, context: torch.Tensor, target: torch.Tensor, actions: torch.Tensor,
             generator: torch.Generator | None) -> torch.Tensor:
        """MSE of the network's prediction (noise, velocity or clean sample, per ``prediction_type``);
        ``context``/``target`` (B, 3, h, w) in [-1, 1] (the future frame), ``actions`` normalised (B, chunk, A)."""
        x0 = self.to_target(context, target)
        noise = torch.randn(x0.shape, generator=generator).to(x0.device)
        t = torch.randint(0, self.config.num_train_timesteps, (len(x0),), generator=generator).to(x0.device)
        noisy = self.train_scheduler.add_noise(x0, noise, t)
        kind = self.config.prediction_type
        goal = noise if kind == "epsilon" else x0 if kind == "sample" else self.train_scheduler.get_velocity(x0, noise, t)
        return F.mse_loss(self.network(noisy, t, context, actions), goal)

    # -- prediction --------------------------------------------------------------------------------
    @torch.no_grad()
    def denoise(self, context: torch.Tensor, actions: torch.Tensor, generator: torch.Generator | None,
                model_fn: ModelFn | None = None) -> torch.Tensor:
        """DDIM from noise to the predicted frames (N, 3, h, w) in [-1, 1]; ``model_fn(x, t)``
        replaces the network (tests pass an oracle; it predicts what ``prediction_type`` names, of
        the diffused quantity, see :meth:`to_target`)."""
        self.network.eval()
        if model_fn is None:
            def model_fn(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
                return self.network(x, t, context, actions)
        h, w = self.config.image_size
        x = torch.randn((len(actions), 3, h, w), generator=generator).to(self.device)
        r = self.target_range
        return self.from_target(context, ddim_sample(model_fn, x, self.inference_scheduler).clamp(-r, r))

    @torch.no_grad()
    def predict_unit(self, frame: np.ndarray, actions: torch.Tensor | np.ndarray,
                     generator: torch.Generator | None = None) -> torch.Tensor:
        """The predicted frames after each of the (N, chunk, A) raw action chunks from one camera
        ``frame``, at the model's size: (N, 3, h, w) in [-1, 1] (:func:`to_uint8` for images)."""
        acts = torch.as_tensor(np.asarray(actions, np.float32) if isinstance(actions, np.ndarray) else actions)
        self.check_actions(acts)
        small = self.small_frames(np.asarray(frame))
        ctx = to_unit(torch.from_numpy(np.ascontiguousarray(small))[None].to(self.device)).expand(len(acts), -1, -1, -1)
        return self.denoise(ctx, self.normalize_actions(acts.to(self.device)), generator)

    def camera_frames(self, x: torch.Tensor) -> np.ndarray:
        """Predictions (N, 3, h, w) in [-1, 1] upsampled (bilinear) to uint8 camera frames (N, H, W, 3)."""
        return to_uint8(F.interpolate(x, size=tuple(self.config.source_image_size), mode="bilinear",
                                      align_corners=False))

    def predict(self, frame: np.ndarray, actions: torch.Tensor | np.ndarray,
                generator: torch.Generator | None = None, camera_size: bool = False) -> np.ndarray:
        """uint8 frames after each of the (N, chunk, A) raw action chunks from one camera ``frame``:
        (N, h, w, 3) at the model's size, or upsampled (bilinear) to the camera's with ``camera_size``."""
        x = self.predict_unit(frame, actions, generator)
        return self.camera_frames(x) if camera_size else to_uint8(x)

    # -- persistence -------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike, card: Mapping[str, Any] | None = None,
             extra: Callable[[Path], None] | None = None) -> None:
        with atomic_dir(path) as tmp:
            meta = {"format": FORMAT_NAME, "version": FORMAT_VERSION, **self.config.to_dict()}
            (tmp / CONFIG).write_text(json.dumps(meta, indent=2) + "\n")
            state = {k: v.detach().cpu().contiguous() for k, v in self.network.state_dict().items()}
            save_file(state, str(tmp / WEIGHTS), metadata={"format": FORMAT_NAME})
            (tmp / CARD).write_text(model_card(self, {**self.info, **(card or {})}))
            if extra is not None:
                extra(tmp)

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> "AVDModel":
        path = Path(path)
        if not (path / CONFIG).is_file() or not (path / WEIGHTS).is_file():
            raise SwmctlError(f"{path} is not a swmctl AVD checkpoint ({CONFIG} / {WEIGHTS} missing)")
        try:
            meta = json.loads((path / CONFIG).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise SwmctlError(f"cannot read {path / CONFIG}: {e}") from None
        if meta.pop("format", None) != FORMAT_NAME:
            raise SwmctlError(f"{path / CONFIG} is not an AVD config")
        version = meta.pop("version", 1)
        if not isinstance(version, int) or version < 2:
            meta.setdefault("target", "frame")
            meta.setdefault("prediction_type", "epsilon")
        model = cls.build(AVDConfig.from_dict(meta))
        try:
            model.network.load_state_dict(load_file(str(path / WEIGHTS)), strict=True)
        except (SafetensorError, RuntimeError, OSError) as e:
            raise SwmctlError(f"cannot load the weights in {path / WEIGHTS}: {str(e).splitlines()[0]}") from None
        model.network.to(device).eval()
        return model


def resolve_avd_checkpoint(path: str | os.PathLike) -> Path:
    """An AVD run folder (its ``last/``) or a checkpoint folder itself."""
    p = Path(path)
    for cand in (p / "last", p):
        if (cand / CONFIG).is_file() and (cand / WEIGHTS).is_file():
            return cand
    raise SwmctlError(f"{p} holds no AVD checkpoint (config.json + model.safetensors)")


def model_card(model: AVDModel, info: Mapping[str, Any]) -> str:
    c = model.config
    lines = [f"# swmctl AVD baseline ({c.world})", "",
             f"- predicts the {c.source_image_size[0]}x{c.source_image_size[1]} camera frame after {c.chunk} actions "
             f"from the current frame, at {c.image_size[0]}x{c.image_size[1]} (upsampled for the world model)",
             f"- pixel U-Net {list(c.channels)}, {c.blocks} residual blocks per level, no attention, actions and the "
             f"diffusion step through adaptive GroupNorm; {model.num_parameters() / 1e6:.2f} M parameters",
             f"- diffusion of the {f'change from the current frame (x {c.residual_gain:g})' if c.target == 'residual' else 'future frame'}: "
             f"DDPM {c.num_train_timesteps} steps ({c.beta_schedule}, {c.prediction_type}), DDIM "
             f"{c.num_inference_steps} steps to predict",
             "- load: `swmctl.avd.model.AVDModel.load(path)`; `predict(frame, actions, generator, camera_size=True)`"]
    lines += [f"- {k}: {v}" for k, v in info.items()]
    return "\n".join(lines) + "\n"
