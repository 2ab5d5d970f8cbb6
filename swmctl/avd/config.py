"""Configuration of the AVD model (the checkpoint's ``config.json``) and of its training runs."""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Mapping

from swmctl.errors import SwmctlError
from swmctl.utils.io import read_yaml_mapping

# Low resolutions that train on a CPU; both sides divisible by 4 for the U-Net's two downsamplings.
IMAGE_SIZES: dict[str, tuple[int, int]] = {"langtable": (48, 80), "ogbench": (56, 56)}
TARGETS = ("residual", "frame")
PREDICTION_TYPES = ("v_prediction", "epsilon", "sample")


def _check_keys(cls: type, data: Mapping[str, Any], what: str) -> None:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise SwmctlError(f"unknown {what} option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")


@dataclass
class AVDConfig:
    """The network and diffusion settings of one AVD model; world facts come from the data."""

    world: str = "langtable"
    source_image_size: tuple[int, int] = (180, 320)
    image_size: tuple[int, int] = (48, 80)
    action_dim: int = 2
    action_low: float = -0.03
    action_high: float = 0.03
    chunk: int = 16  # actions between the conditioning frame and the predicted one
    # DIAMOND-style U-Net: channels per level, residual blocks per level, no attention
    channels: tuple[int, ...] = (32, 32, 64)
    blocks: int = 2
    groups: int = 8
    embed_dim: int = 128  # diffusion-step and action embeddings (summed) that drive adaptive GroupNorm
    num_train_timesteps: int = 100
    num_inference_steps: int = 4  # DDIM steps per prediction: MPPI predicts 16 x 11 frames per chunk
    beta_schedule: str = "squaredcos_cap_v2"
    # what is diffused: "residual" = (frame t+chunk - frame t) / 2, added back to frame t after
    # sampling, so a model that has learnt nothing yet predicts "no change" rather than noise
    # (most pixels do not move in a chunk); "frame" = the future frame itself (version-1 checkpoints)
    target: str = "residual"
    # the residual is multiplied by this before it is diffused (and the sampler clips at +-gain).
    # Diffusion's noise has unit variance, so a network's relative error in its output becomes an
    # absolute error of the diffused quantity: a target much smaller than the noise is predicted
    # with a floor of error that copying the frame does not have. OGBench's frames change little
    # in 16 actions (repeating the current frame scores 48.8 dB at 56x56, LangTable's 24.5 dB), so
    # OGBench wants a gain > 1 (docs/baselines.md); 1 is the version-2 behaviour.
    residual_gain: float = 1.0
    # what the network predicts (diffusers' prediction_type). Not "epsilon": the first of a few
    # trailing DDIM steps starts at alpha_bar = 2.4e-7 (t = 99, squared cosine), where the frame
    # implied by a predicted noise is divided by sqrt(alpha_bar) = 5e-4, so any error in it is
    # clipped garbage; "v_prediction" is well conditioned at every noise level (Salimans & Ho 2022).
    prediction_type: str = "v_prediction"

    def check(self) -> None:
        if self.target not in TARGETS:
            raise SwmctlError(f"target must be one of {', '.join(TARGETS)}, got {self.target!r}")
        if self.prediction_type not in PREDICTION_TYPES:
            raise SwmctlError(f"prediction_type must be one of {', '.join(PREDICTION_TYPES)}, "
                              f"got {self.prediction_type!r}")
        if not (isinstance(self.residual_gain, (int, float)) and 0 < self.residual_gain <= 1000):
            raise SwmctlError(f"residual_gain must be in (0, 1000], got {self.residual_gain!r}")
        if self.chunk < 1 or self.action_dim < 1 or self.blocks < 1 or not self.channels:
            raise SwmctlError("chunk, action_dim, blocks and channels must be >= 1")
        for c in self.channels:
            if c < self.groups or c % self.groups:
                raise SwmctlError(f"channel count {c} is not a multiple of groups={self.groups}")
        f = 2 ** (len(self.channels) - 1)
        h, w = self.image_size
        if h % f or w % f or h < f or w < f:
            raise SwmctlError(f"image_size {h}x{w} must be divisible by {f} (2 ** (levels - 1))")
        if not 1 <= self.num_inference_steps <= self.num_train_timesteps:
            raise SwmctlError(f"num_inference_steps must be in [1, num_train_timesteps={self.num_train_timesteps}]")

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "AVDConfig":
        _check_keys(cls, d, "AVD model")
        tuples = {"source_image_size", "image_size", "channels"}
        return cls(**{k: tuple(v) if k in tuples and isinstance(v, (list, tuple)) else v for k, v in d.items()})


DATA_FIELDS = ("world", "source_image_size", "action_dim", "action_low", "action_high")


@dataclass
class AVDTrainConfig:
    """One AVD training run (the run folder's ``config.yaml``)."""

    max_steps: int = 100_000
    max_minutes: float = 60.0
    batch_size: int = 16
    lr: float = 3e-4
    warmup_steps: int = 100
    grad_clip: float = 1.0
    val_episodes: int = 8
    eval_every: int = 200
    psnr_pairs: int = 8  # held-out pairs predicted at each evaluation (PSNR vs the true frame)
    seed: int = 0
    device: str = "cpu"
    threads: int = 0
    model: dict[str, Any] = field(default_factory=dict)  # AVDConfig overrides

    @classmethod
    def from_yaml(cls, path: str | os.PathLike | None, overrides: Mapping[str, Any] | None = None) -> "AVDTrainConfig":
        data: dict[str, Any] = read_yaml_mapping(path) if path is not None else {}
        data.update({k: v for k, v in (overrides or {}).items() if v is not None})
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "AVDTrainConfig":
        _check_keys(cls, data, "config")
        cfg = cls(**dict(data))
        cfg.check()
        return cfg

    def check(self) -> None:
        for name in ("max_steps", "batch_size", "eval_every", "val_episodes", "psnr_pairs"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise SwmctlError(f"{name} must be an integer >= 1, got {v!r}")
        if not (isinstance(self.lr, (int, float)) and self.lr > 0 and math.isfinite(self.lr)):
            raise SwmctlError(f"lr must be a positive number, got {self.lr!r}")
        if not (isinstance(self.max_minutes, (int, float)) and self.max_minutes > 0):
            raise SwmctlError(f"max_minutes must be > 0, got {self.max_minutes!r}")
        if self.device not in ("cpu", "cuda", "auto"):
            raise SwmctlError(f"device must be cpu, cuda or auto, got {self.device!r}")
        if not isinstance(self.model, dict):
            raise SwmctlError("model must be a mapping of network options")
        bad = sorted(set(self.model) & set(DATA_FIELDS))
        if bad:
            raise SwmctlError(f"model option(s) {', '.join(bad)} come from the data and cannot be set")
        AVDConfig.from_dict(self.model)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
