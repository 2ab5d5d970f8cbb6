"""Configuration of the base diffusion policy: per-world facts, the network, the training run.

``PolicyConfig`` describes one trained policy (it is saved as the checkpoint's ``config.json``);
``PolicyTrainConfig`` describes one training run (saved as the run folder's ``config.yaml``).
Both are plain dataclasses so a YAML file or the CLI can override any field, and both reject
unknown keys with a one-line :class:`~swmctl.errors.SwmctlError`.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping


from swmctl.errors import SwmctlError
from swmctl.utils.io import read_yaml_mapping
from swmctl.utils.schema import load_dataclass, with_context


@dataclass(frozen=True)
class WorldSpec:
    """What a policy must know about a world's observations and actions."""

    source_image_size: tuple[int, int]  # the camera frame the env renders (H, W)
    image_size: tuple[int, int]  # the encoder's input, an integer downsampling of the camera frame
    action_dim: int
    action_low: float  # env action bounds: sampled actions are clipped to them
    action_high: float
    state_keys: tuple[str, ...]  # low-dimensional proprioception fed next to the image


WORLDS: dict[str, WorldSpec] = {
    # LangTable: the peg position is the robot's own state; blocks must be read from the image.
    # 45x80 (a quarter of the camera side): 3.4x the training throughput of 90x160 with the
    # smaller U-Net below, and a better policy after the same 10 minutes (docs/base-policy.md).
    "langtable": WorldSpec((180, 320), (45, 80), 2, -0.03, 0.03, ("peg_xy",)),
    # OGBench cubes: gripper position and opening (the arm's proprioception).
    "ogbench": WorldSpec((224, 224), (112, 112), 5, -1.0, 1.0, ("gripper_pos", "gripper_opening")),
}


def world_spec(world: str) -> WorldSpec:
    spec = WORLDS.get(world)
    if spec is None:
        raise SwmctlError(f"no diffusion-policy settings for env {world!r}; known: {', '.join(sorted(WORLDS))}")
    return spec


@dataclass
class PolicyConfig:
    """The network and diffusion settings of one policy (the checkpoint's ``config.json``).

    ``world``, ``task``, sizes and dims are filled from the data by the trainer; the rest are
    the defaults below unless a run's ``model:`` section overrides them.
    """

    world: str = "langtable"
    task: str = ""
    source_image_size: tuple[int, int] = (180, 320)
    image_size: tuple[int, int] = (45, 80)
    action_dim: int = 2
    action_low: float = -0.03
    action_high: float = 0.03
    state_keys: tuple[str, ...] = ()
    state_dim: int = 0  # 0: image only
    # Privileged per-step states the encoder learns to predict from the image during training
    # only (an auxiliary loss; the policy never reads them when it acts), e.g. LangTable's
    # block_xy: where each block is (docs/base-policy.md: with 1,800 demonstrations).
    aux_state_keys: tuple[str, ...] = ()
    aux_dim: int = 0
    obs_steps: int = 2
    horizon: int = 16  # actions[0] is the action to take at the latest observation
    # observation encoder: "resnet", a GroupNorm ResNet over the stacked observation frames,
    # trained with the policy; or "swm_features", the frozen image encoder of a trained world
    # model (copied in from PolicyTrainConfig.swm_encoder) read by a small trained head: its
    # features are computed once per frame before training, and only the head and the U-Net
    # train (the U-Net still bounds a step's cost; measured worse on stacking, docs/base-policy.md)
    encoder: str = "resnet"
    feature_channels: int = 64  # swm_features: the world model's image-encoder channels
    feature_pool: int = 2  # swm_features: average-pool the feature map by this factor first
    head_channels: int = 64  # swm_features: the trained head's convolution width
    stem_patch: int = 4  # the stem is a stem_patch x stem_patch conv with that stride (patchify)
    encoder_channels: tuple[int, ...] = (32, 64, 128)  # stem, then one stride-2 residual stage each
    num_keypoints: int = 32  # spatial-softmax keypoints on the last feature map
    obs_feature_dim: int = 128
    # ConditionalUnet1D over the action chunk
    # Chi et al. use (256, 512, 1024); chunks of 16 x 2 actions need far less, and on a CPU the
    # U-Net's cost is what bounds the number of epochs a policy sees.
    down_dims: tuple[int, ...] = (32, 64, 128)
    kernel_size: int = 5
    n_groups: int = 8
    step_embed_dim: int = 64
    # diffusion
    num_train_timesteps: int = 100
    num_inference_steps: int = 10
    beta_schedule: str = "squaredcos_cap_v2"

    def check(self) -> None:
        if self.obs_steps < 1 or self.horizon < 1 or self.action_dim < 1:
            raise SwmctlError("obs_steps, horizon and action_dim must be >= 1")
        if len(self.down_dims) < 1 or self.horizon % (2 ** (len(self.down_dims) - 1)):
            raise SwmctlError(f"horizon {self.horizon} must be divisible by 2**(len(down_dims) - 1) "
                              f"= {2 ** (len(self.down_dims) - 1)}")
        for c in (*self.down_dims, *self.encoder_channels):
            if c % self.n_groups or c < self.n_groups:
                raise SwmctlError(f"channel count {c} is not a multiple of n_groups={self.n_groups}")
        if self.encoder not in ENCODERS:
            raise SwmctlError(f"encoder must be one of {', '.join(ENCODERS)}, got {self.encoder!r}")
        for name in ("feature_channels", "feature_pool", "head_channels"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise SwmctlError(f"{name} must be an integer >= 1, got {v!r}")
        if self.encoder == "swm_features" and self.head_channels % self.n_groups:
            raise SwmctlError(f"head_channels {self.head_channels} is not a multiple of n_groups={self.n_groups}")
        if self.stem_patch < 1:
            raise SwmctlError(f"stem_patch must be >= 1, got {self.stem_patch}")
        if len(self.encoder_channels) < 2:
            raise SwmctlError("encoder_channels needs a stem and at least one stage, e.g. [32, 64, 128]")
        if self.kernel_size < 1 or self.kernel_size % 2 == 0:
            raise SwmctlError(f"kernel_size must be odd, got {self.kernel_size}")
        if not 1 <= self.num_inference_steps <= self.num_train_timesteps:
            raise SwmctlError(f"num_inference_steps must be in [1, num_train_timesteps={self.num_train_timesteps}]")
        sh, sw = self.source_image_size
        h, w = self.image_size
        if h < 8 or w < 8 or sh % h or sw % w:
            raise SwmctlError(f"image_size {h}x{w} must divide the camera frame {sh}x{sw} by an integer factor")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "PolicyConfig":
        return load_dataclass(cls, d, "policy", noun="model")


ENCODERS = ("resnet", "swm_features")

# Model fields the trainer sets from the data; a run's ``model:`` section may not override them.
DATA_FIELDS = ("world", "task", "source_image_size", "action_dim", "action_low", "action_high", "state_keys",
               "state_dim", "aux_state_keys", "aux_dim")


@dataclass
class PolicyTrainConfig:
    """One training run (the run folder's ``config.yaml``)."""

    max_steps: int = 100_000
    max_minutes: float = 15.0  # wall-clock budget across resumes; whichever of steps / minutes comes first
    batch_size: int = 64  # observation windows per step
    noise_samples: int = 2  # diffusion noise draws per window: the encoder runs once for all of them
    lr: float = 1e-3
    weight_decay: float = 1e-6
    betas: tuple[float, float] = (0.95, 0.999)
    warmup_steps: int = 100
    grad_clip: float = 1.0
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    random_shift: int = 4  # pixels of random-shift augmentation at the encoder's resolution
    use_state: bool = True  # feed the world's low-dimensional state (LangTable peg_xy, OGBench gripper)
    # auxiliary targets: privileged states (e.g. [block_xy]) predicted from the encoder's image
    # features at the latest observation, MSE on min-max normalised values, times aux_weight
    aux_state_keys: tuple[str, ...] = ()
    aux_weight: float = 1.0
    val_episodes: int = 8  # held out for the best-checkpoint denoising loss (at most 10% of episodes)
    val_noise_draws: int = 2
    eval_every: int = 200  # steps between held-out evaluations and checkpoints
    seed: int = 0
    device: str = "cpu"  # cpu | cuda | auto
    # CPU threads for torch (0: swmctl.utils.threads chooses from the load). On a shared 2-core machine 1 is much
    # faster than 2: with another busy process, every small op waits for a descheduled thread
    # (measured 128 vs 6 windows/s).
    threads: int = 0
    model: dict[str, Any] = field(default_factory=dict)  # PolicyConfig overrides
    # model.encoder swm_features: the world-model run (or checkpoint) whose image encoder is
    # copied into the policy and frozen; a resumed run keeps the copy it has
    swm_encoder: str | None = None
    # a trained base policy (run folder or checkpoint) to start from: its network, weights and action
    # normalisation, with a fresh optimiser and schedule (train longer, or on new data); a resumed
    # run keeps its own weights
    init_from: str | None = None

    @classmethod
    def from_yaml(cls, path: str | os.PathLike | None,
                  overrides: Mapping[str, Any] | None = None) -> "PolicyTrainConfig":
        """Defaults, then the YAML file's options, then the non-None ``overrides``."""
        data: dict[str, Any] = read_yaml_mapping(path) if path is not None else {}
        data.update({k: v for k, v in (overrides or {}).items() if v is not None})
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "PolicyTrainConfig":
        cfg = load_dataclass(cls, data, "policy train config")
        with_context(cfg.check, "policy train config")
        return cfg

    def check(self) -> None:
        for name in ("max_steps", "batch_size", "noise_samples", "eval_every", "val_noise_draws", "val_episodes"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise SwmctlError(f"{name} must be an integer >= 1, got {v!r}")
        for name in ("warmup_steps", "random_shift", "threads"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise SwmctlError(f"{name} must be an integer >= 0, got {v!r}")
        if not (isinstance(self.lr, (int, float)) and self.lr > 0 and math.isfinite(self.lr)):
            raise SwmctlError(f"lr must be a positive number, got {self.lr!r}")
        if not (isinstance(self.aux_weight, (int, float)) and not isinstance(self.aux_weight, bool)
                and self.aux_weight > 0 and math.isfinite(self.aux_weight)):
            raise SwmctlError(f"aux_weight must be a positive number, got {self.aux_weight!r}")
        if not all(isinstance(k, str) and k for k in self.aux_state_keys):
            raise SwmctlError(f"aux_state_keys must be a list of state names, got {list(self.aux_state_keys)!r}")
        if not (isinstance(self.max_minutes, (int, float)) and self.max_minutes > 0):
            raise SwmctlError(f"max_minutes must be > 0, got {self.max_minutes!r}")
        if len(self.betas) != 2 or not all(0 <= b < 1 for b in self.betas):
            raise SwmctlError(f"betas must be two numbers in [0, 1), got {self.betas!r}")
        if not 0 < self.ema_max_decay < 1 or self.ema_power <= 0:
            raise SwmctlError("ema_max_decay must be in (0, 1) and ema_power > 0")
        if self.device not in ("cpu", "cuda", "auto"):
            raise SwmctlError(f"device must be cpu, cuda or auto, got {self.device!r}")
        if not isinstance(self.model, dict):
            raise SwmctlError("model must be a mapping of network options")
        bad = sorted(set(self.model) & set(DATA_FIELDS))
        if bad:
            raise SwmctlError(f"model option(s) {', '.join(bad)} come from the data and cannot be set")
        model = PolicyConfig.from_dict(self.model)  # unknown model keys fail here, before any data is read
        if self.swm_encoder is not None and not isinstance(self.swm_encoder, str):
            raise SwmctlError(f"swm_encoder must be a path, got {self.swm_encoder!r}")
        if self.init_from is not None:
            if not isinstance(self.init_from, str) or not self.init_from:
                raise SwmctlError(f"init_from must be a path, got {self.init_from!r}")
            if self.model or self.swm_encoder is not None:
                raise SwmctlError("init_from takes the network from its checkpoint: leave out model options "
                                  "and swm_encoder")
        elif (model.encoder == "swm_features") != (self.swm_encoder is not None):
            raise SwmctlError("model.encoder swm_features and swm_encoder (a world-model run) go together: "
                              "give both or neither")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["betas"] = list(self.betas)
        d["aux_state_keys"] = list(self.aux_state_keys)
        for key in ("swm_encoder", "init_from"):
            if d[key] is None:  # left out, so configs (and table cell keys) from before them are unchanged
                del d[key]
        return d
