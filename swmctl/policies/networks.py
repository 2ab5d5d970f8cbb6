"""The diffusion policy's networks: an observation encoder and a ConditionalUnet1D (Chi et al.).

Everything uses GroupNorm, never BatchNorm: the policy is run from its EMA weights, and
BatchNorm's running statistics do not average well across weights (the diffusion policy
authors' observation).
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from swmctl.policies.config import PolicyConfig
from swmctl.utils.coords import with_coordinates


# --- observation encoder ------------------------------------------------------------------------
class ResBlock2d(nn.Module):
    """A ResNet basic block with GroupNorm; ``stride`` 2 halves the feature map."""

    def __init__(self, c_in: int, c_out: int, stride: int, groups: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.norm1 = nn.GroupNorm(groups, c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.norm2 = nn.GroupNorm(groups, c_out)
        self.skip: nn.Module = nn.Identity()
        if stride != 1 or c_in != c_out:
            self.skip = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.GroupNorm(groups, c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.norm1(self.conv1(x)))
        return F.relu(self.norm2(self.conv2(y)) + self.skip(x))


class SpatialSoftmax(nn.Module):
    """Expected (x, y) image position of each of ``k`` learned keypoint maps: (B, 2k) in [-1, 1]."""

    def __init__(self, c_in: int, k: int):
        super().__init__()
        self.keypoints = nn.Conv2d(c_in, k, 1)
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, h, w = x.shape
        logits = self.keypoints(x).flatten(2) / self.log_temperature.exp()
        attn = logits.softmax(-1)  # (B, k, h*w)
        ys = torch.linspace(-1, 1, h, device=x.device, dtype=x.dtype)
        xs = torch.linspace(-1, 1, w, device=x.device, dtype=x.dtype)
        grid = torch.stack(torch.meshgrid(ys, xs, indexing="ij"), -1).view(h * w, 2)
        return (attn @ grid).flatten(1)


class ObsEncoder(nn.Module):
    """Stacked observation frames (B, obs_steps, 3, h, w) in [0, 1] -> features (B, obs_feature_dim).

    The ``obs_steps`` frames are stacked on the channel axis and encoded together (early fusion):
    half the convolution cost of encoding each frame separately, which matters on a CPU, and the
    first layer sees the motion between the frames directly. Two coordinate channels give the
    convolutions absolute position. The stem is a strided "patchify" convolution (4x4, stride 4 by
    default): it costs a third of a stride-2 stem followed by a residual stage at half
    resolution (measured on this CPU) and still sees every input pixel. The last feature map is
    read by spatial-softmax keypoints (where things are) and global average pooling (what is there).
    """

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        ch = cfg.encoder_channels
        g = cfg.n_groups
        p = cfg.stem_patch
        self.stem = nn.Sequential(nn.Conv2d(3 * cfg.obs_steps + 2, ch[0], p, p, (p - 1) // 2 if p > 1 else 0,
                                            bias=False), nn.GroupNorm(g, ch[0]), nn.ReLU())
        self.stages = nn.Sequential(*[ResBlock2d(a, b, 2, g) for a, b in zip(ch[:-1], ch[1:])])
        self.keypoints = SpatialSoftmax(ch[-1], cfg.num_keypoints)
        self.out = nn.Sequential(nn.Linear(2 * cfg.num_keypoints + ch[-1], cfg.obs_feature_dim),
                                 nn.LayerNorm(cfg.obs_feature_dim))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        b, t, c, h, w = frames.shape
        x = self.stages(self.stem(with_coordinates(frames.reshape(b, t * c, h, w) * 2 - 1)))
        return self.out(torch.cat([self.keypoints(x), x.mean((2, 3))], 1))


class SWMFeatureEncoder(nn.Module):
    """Observation frames (B, obs_steps, 3, h, w) in [0, 1] -> features (B, obs_feature_dim),
    through the frozen image encoder of a trained world model (``features``, copied in by the
    trainer) and a small trained head.

    The world model learned from the same camera frames to say where each cube is and whether
    the gripper holds it; the bet is that its feature map carries what a policy must read (on
    stacking it measured worse than :class:`ObsEncoder` so far, docs/base-policy.md). Frozen, it
    can be computed once per frame of the data set (:meth:`frame_features`); training then runs
    only the head and the U-Net (:meth:`from_features`). The head reads the stacked frames'
    average-pooled maps with two coordinate channels (a 1x1 and a 3x3 convolution), then spatial-
    softmax keypoints and global average pooling, as :class:`ObsEncoder` does.
    """

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        from swmctl.model.embedded import ConvEncoder  # the world model's own image encoder

        self.pool = cfg.feature_pool
        self.features = ConvEncoder(cfg.feature_channels)
        self.features.requires_grad_(False)
        c, g = cfg.head_channels, cfg.n_groups
        self.head = nn.Sequential(nn.Conv2d(cfg.obs_steps * cfg.feature_channels + 2, c, 1), nn.GroupNorm(g, c),
                                  nn.ReLU(), nn.Conv2d(c, c, 3, 1, 1), nn.GroupNorm(g, c), nn.ReLU())
        self.keypoints = SpatialSoftmax(c, cfg.num_keypoints)
        self.out = nn.Sequential(nn.Linear(2 * cfg.num_keypoints + c, cfg.obs_feature_dim),
                                 nn.LayerNorm(cfg.obs_feature_dim))

    @torch.no_grad()
    def frame_features(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, 3, h, w) in [0, 1] -> the frozen, pooled feature maps (N, C, h / 4 / pool, w / 4 / pool)."""
        f = self.features(frames)
        return F.avg_pool2d(f, self.pool) if self.pool > 1 else f

    def from_features(self, feats: torch.Tensor) -> torch.Tensor:
        """(B, obs_steps, C, h', w') maps of :meth:`frame_features` -> (B, obs_feature_dim)."""
        b, t, c, h, w = feats.shape
        x = self.head(with_coordinates(feats.reshape(b, t * c, h, w)))
        return self.out(torch.cat([self.keypoints(x), x.mean((2, 3))], 1))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        b, t = frames.shape[:2]
        f = self.frame_features(frames.flatten(0, 1))
        return self.from_features(f.view(b, t, *f.shape[1:]))


# --- ConditionalUnet1D ---------------------------------------------------------------------------
class SinusoidalPosEmb(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freq = torch.exp(torch.arange(half, device=t.device, dtype=torch.float32) * (-math.log(10000) / (half - 1)))
        arg = t.float()[:, None] * freq[None]
        return torch.cat([arg.sin(), arg.cos()], -1)


class Conv1dBlock(nn.Module):
    """Conv1d -> GroupNorm -> Mish."""

    def __init__(self, c_in: int, c_out: int, kernel: int, groups: int):
        super().__init__()
        self.block = nn.Sequential(nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2), nn.GroupNorm(groups, c_out),
                                   nn.Mish())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class CondResBlock1d(nn.Module):
    """Two conv blocks; between them FiLM (per-channel scale and bias) from the conditioning."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int, groups: int):
        super().__init__()
        self.block1 = Conv1dBlock(c_in, c_out, kernel, groups)
        self.block2 = Conv1dBlock(c_out, c_out, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.skip: nn.Module = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        y = self.block1(x) * scale + bias
        return self.block2(y) + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """Noise prediction over an action chunk (B, horizon, action_dim), conditioned on a global
    vector (observation features) and the diffusion step; stride-2 down/up sampling with skips."""

    def __init__(self, action_dim: int, global_cond_dim: int, down_dims: tuple[int, ...], kernel: int,
                 groups: int, step_embed_dim: int):
        super().__init__()
        self.step_encoder = nn.Sequential(SinusoidalPosEmb(step_embed_dim), nn.Linear(step_embed_dim, 4 * step_embed_dim),
                                          nn.Mish(), nn.Linear(4 * step_embed_dim, step_embed_dim))
        cond_dim = step_embed_dim + global_cond_dim
        dims = [action_dim, *down_dims]
        pairs = list(zip(dims[:-1], dims[1:]))

        def res(a: int, b: int) -> CondResBlock1d:
            return CondResBlock1d(a, b, cond_dim, kernel, groups)

        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(pairs):
            last = i == len(pairs) - 1
            self.down.append(nn.ModuleList([res(a, b), res(b, b),
                                            nn.Identity() if last else nn.Conv1d(b, b, 3, 2, 1)]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([res(mid, mid), res(mid, mid)])
        self.up = nn.ModuleList()
        for i, (a, b) in enumerate(reversed(pairs[1:])):
            self.up.append(nn.ModuleList([res(2 * b, a), res(a, a), nn.ConvTranspose1d(a, a, 4, 2, 1)]))
        self.final = nn.Sequential(Conv1dBlock(down_dims[0], down_dims[0], kernel, groups),
                                   nn.Conv1d(down_dims[0], action_dim, 1))

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor, global_cond: torch.Tensor) -> torch.Tensor:
        x = sample.transpose(1, 2)  # (B, A, T): convolve over time
        t = timestep.expand(len(x)) if timestep.ndim == 0 else timestep
        cond = torch.cat([self.step_encoder(t), global_cond], -1)
        skips = []
        for r1, r2, downsample in self.down:
            x = r2(r1(x, cond), cond)
            skips.append(x)
            x = downsample(x)
        for r in self.mid:
            x = r(x, cond)
        for r1, r2, upsample in self.up:
            x = torch.cat([x, skips.pop()], 1)
            x = upsample(r2(r1(x, cond), cond))
        return self.final(x).transpose(1, 2)


class PolicyNetwork(nn.Module):
    """Encoder + U-Net: ``encode`` the observations once, then ``denoise`` any number of chunks."""

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        self.config = cfg
        self.encoder: ObsEncoder | SWMFeatureEncoder = (SWMFeatureEncoder(cfg) if cfg.encoder == "swm_features"
                                                        else ObsEncoder(cfg))
        cond_dim = cfg.obs_feature_dim + cfg.obs_steps * cfg.state_dim
        self.unet = ConditionalUnet1D(cfg.action_dim, cond_dim, tuple(cfg.down_dims), cfg.kernel_size, cfg.n_groups,
                                      cfg.step_embed_dim)
        # training-only readout of privileged state from the image features (PolicyConfig.aux_state_keys)
        self.aux_head = nn.Linear(cfg.obs_feature_dim, cfg.aux_dim) if cfg.aux_dim else None

    @property
    def precomputes_features(self) -> bool:
        """Whether the encoder's frame features are frozen (the trainer computes them once)."""
        return isinstance(self.encoder, SWMFeatureEncoder)

    def encode(self, frames: torch.Tensor, states: torch.Tensor | None) -> torch.Tensor:
        """frames (B, obs_steps, 3, h, w) in [0, 1]; states (B, obs_steps, S) normalised, or None."""
        return self.encode_with_aux(frames, states)[0]

    def encode_with_aux(self, frames: torch.Tensor, states: torch.Tensor | None,
                        features: bool = False) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The conditioning of :meth:`encode` and the auxiliary state prediction (None without an
        aux head). ``features``: ``frames`` are already the frozen encoder's per-frame maps
        (B, obs_steps, C, h', w'), see :class:`SWMFeatureEncoder`."""
        if features:
            if not isinstance(self.encoder, SWMFeatureEncoder):
                raise ValueError("precomputed features need the swm_features encoder")
            image = self.encoder.from_features(frames)
        else:
            image = self.encoder(frames)
        aux = self.aux_head(image) if self.aux_head is not None else None
        feats = image
        if self.config.state_dim:
            if states is None:
                raise ValueError("this policy reads low-dimensional state; pass the observation states")
            feats = torch.cat([feats, states.flatten(1)], -1)
        return feats, aux

    def denoise(self, noisy: torch.Tensor, timestep: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        return self.unet(noisy, timestep, cond)
