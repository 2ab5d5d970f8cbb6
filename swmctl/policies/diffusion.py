"""``DiffusionPolicy``: a per-task base policy that samples action chunks from two observations.

Training follows Chi et al.'s diffusion policy: DDPM (100 steps, squared-cosine betas, epsilon
prediction, clipped samples) over min-max normalised 16-step action chunks, conditioned on the
encoded last two observations. Sampling uses DDIM with 10 steps from the same betas. The
checkpoint folder holds ``config.json``, ``model.safetensors`` (the EMA weights),
``normalization.json`` and a model card; it is written atomically and read without pickle.

``actions[0]`` of a sampled chunk is the action to take at the latest observation (see
:mod:`swmctl.policies.windows` for why the chunk starts there).
"""

from __future__ import annotations

import json
import os
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import DDIMScheduler, DDPMScheduler
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from swmctl.errors import SwmctlError
from swmctl.policies.config import PolicyConfig
from swmctl.policies.networks import PolicyNetwork
from swmctl.policies.normalize import PolicyNormalization
from swmctl.utils.images import downsample
from swmctl.utils.io import atomic_dir

FORMAT_NAME = "swmctl-diffusion-policy"
FORMAT_VERSION = 1
CONFIG = "config.json"
WEIGHTS = "model.safetensors"
CARD = "README.md"

StateLike = Mapping[str, Any] | np.ndarray | Sequence[float]


# --- schedulers -----------------------------------------------------------------------------------
def make_train_scheduler(cfg: PolicyConfig, prediction_type: str = "epsilon", clip_range: float = 1.0) -> DDPMScheduler:
    return DDPMScheduler(num_train_timesteps=cfg.num_train_timesteps, beta_schedule=cfg.beta_schedule,
                         clip_sample=True, clip_sample_range=clip_range, prediction_type=prediction_type,
                         variance_type="fixed_small")


def make_inference_scheduler(cfg: PolicyConfig, prediction_type: str = "epsilon",
                             clip_range: float = 1.0) -> DDIMScheduler:
    """DDIM over the training betas. "trailing" spacing starts at the last training step
    (99, 89, ..., 9 for 10 of 100) so sampling begins from the pure-noise level it was trained
    on; diffusers' default "leading" spacing would start at 90."""
    sched = DDIMScheduler(num_train_timesteps=cfg.num_train_timesteps, beta_schedule=cfg.beta_schedule,
                          clip_sample=True, clip_sample_range=clip_range, set_alpha_to_one=True,
                          prediction_type=prediction_type, timestep_spacing="trailing")
    sched.set_timesteps(cfg.num_inference_steps)
    return sched


def ddim_sample(eps_model: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], x: torch.Tensor,
                scheduler: DDIMScheduler) -> torch.Tensor:
    """Deterministic DDIM (eta = 0) from the noise ``x`` down to a clean normalised chunk."""
    for t in scheduler.timesteps:
        eps = eps_model(x, t.to(x.device))
        x = scheduler.step(eps, int(t), x).prev_sample
    return x


# --- inputs ---------------------------------------------------------------------------------------
def state_vector(state: StateLike, keys: Sequence[str]) -> np.ndarray:
    """One step's low-dim state as a flat float32 vector, in the order of ``keys``.

    ``state`` is an array already in that layout, or a mapping holding the keys (such as a
    LangTable ``info`` dict), or one holding them under ``"state"`` (OGBench's gym ``info``).
    """
    if isinstance(state, Mapping):
        src = state
        if any(k not in src for k in keys) and isinstance(state.get("state"), Mapping):
            src = state["state"]
        missing = [k for k in keys if k not in src]
        if missing:
            raise SwmctlError(f"observation state lacks {', '.join(missing)} (the policy reads {', '.join(keys)})")
        return np.concatenate([np.asarray(src[k], np.float32).reshape(-1) for k in keys])
    return np.asarray(state, np.float32).reshape(-1)


def obs_state_array(obs_state: Any, keys: Sequence[str], obs_steps: int, state_dim: int) -> np.ndarray:
    """The low-dim states of the last ``obs_steps`` observations as (obs_steps, state_dim).

    Accepts an (obs_steps, S) array; a list of per-step states (mappings such as env ``info``
    dicts, or vectors); a mapping of per-key arrays stacked over the steps (``{"peg_xy":
    states["peg_xy"][t - 1:t + 1]}``); or a single step's state, which stands for all steps.
    """
    if isinstance(obs_state, (list, tuple)) and obs_state and not np.isscalar(obs_state[0]):
        vecs = [state_vector(s, keys) for s in obs_state]
        if len({v.size for v in vecs}) != 1:
            raise SwmctlError(f"obs_state steps differ in size: {[v.size for v in vecs]}")
        st = np.stack(vecs)
    elif isinstance(obs_state, Mapping):
        st = state_vector(obs_state, keys)
        if st.size == obs_steps * state_dim and obs_steps > 1:  # stacked per key
            src = obs_state if all(k in obs_state for k in keys) else obs_state["state"]
            st = np.concatenate([np.asarray(src[k], np.float32).reshape(obs_steps, -1) for k in keys], 1)
    else:
        st = np.asarray(obs_state, np.float32)
        if st.size == obs_steps * state_dim:
            st = st.reshape(obs_steps, state_dim)
    if st.ndim == 1 and st.size == state_dim:  # one step: the start of an episode
        st = np.repeat(st[None], obs_steps, 0)
    if st.shape != (obs_steps, state_dim):
        raise SwmctlError(f"obs_state must hold {obs_steps} steps of {state_dim} values ({', '.join(keys)}), "
                          f"got shape {st.shape}")
    return st


class DiffusionPolicy:
    """A trained network with its normalisation; see the module docstring."""

    def __init__(self, network: PolicyNetwork, normalization: PolicyNormalization,
                 info: Mapping[str, Any] | None = None):
        cfg = network.config
        if normalization.action.dim != cfg.action_dim:
            raise SwmctlError(f"normalisation has {normalization.action.dim} action dims, the network {cfg.action_dim}")
        if cfg.state_dim and (normalization.state is None or normalization.state.dim != cfg.state_dim):
            raise SwmctlError(f"the network reads {cfg.state_dim} state dims but the normalisation does not match")
        self.network = network
        self.normalization = normalization
        self.info = dict(info or {})  # training facts shown in the model card
        self.train_scheduler = make_train_scheduler(cfg)
        self.inference_scheduler = make_inference_scheduler(cfg)

    @property
    def config(self) -> PolicyConfig:
        return self.network.config

    @property
    def device(self) -> torch.device:
        return next(self.network.parameters()).device

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.network.parameters())

    # -- inputs ---------------------------------------------------------------------------------
    def frames_tensor(self, frames: np.ndarray) -> torch.Tensor:
        """uint8 camera frames (B, obs_steps, H, W, 3) -> (B, obs_steps, 3, h, w) floats in [0, 1]."""
        small = downsample(frames, tuple(self.config.image_size), what="policy")
        x = torch.from_numpy(np.ascontiguousarray(small)).to(self.device)
        return x.permute(0, 1, 4, 2, 3).float() / 255.0

    def _check_frames(self, obs_frames: np.ndarray) -> np.ndarray:
        f = np.asarray(obs_frames)
        to = self.config.obs_steps
        if f.ndim == 3:  # a single frame: the start of an episode, as in training
            f = np.repeat(f[None], to, axis=0)
        h, w = self.config.source_image_size
        if f.dtype != np.uint8 or f.shape != (to, h, w, 3):
            raise SwmctlError(f"obs_frames must be uint8 ({to}, {h}, {w}, 3) ({self.config.world} camera frames), "
                              f"got {f.dtype} {f.shape}")
        return f

    def _check_states(self, obs_state: Any) -> torch.Tensor | None:
        cfg = self.config
        if not cfg.state_dim:
            return None
        if obs_state is None:
            raise SwmctlError(f"this policy reads the low-dim state ({', '.join(cfg.state_keys)}); pass obs_state")
        st = obs_state_array(obs_state, cfg.state_keys, cfg.obs_steps, cfg.state_dim)
        if not np.all(np.isfinite(st)):
            raise SwmctlError("obs_state holds NaN or infinite values")
        assert self.normalization.state is not None
        return self.normalization.state.normalize(torch.from_numpy(st).to(self.device))[None]

    # -- training loss ---------------------------------------------------------------------------
    def loss(self, frames: torch.Tensor, states: torch.Tensor | None, actions: torch.Tensor,
             generator: torch.Generator | None, noise_samples: int = 1,
             network: PolicyNetwork | None = None, features: bool = False) -> torch.Tensor:
        """Epsilon-prediction MSE for a batch of windows.

        ``frames`` (B, obs_steps, 3, h, w) in [0, 1], ``states`` (B, obs_steps, S) and
        ``actions`` (B, horizon, A) already normalised. Each window's observations are encoded
        once and ``noise_samples`` noisy versions of its chunk are denoised against them.
        Noise and timesteps are drawn from ``generator`` (on the CPU, so runs are reproducible
        whatever the device). ``features``: ``frames`` are the frozen encoder's precomputed maps
        (:class:`~swmctl.policies.networks.SWMFeatureEncoder`).
        """
        return self.loss_terms(frames, states, actions, generator, noise_samples, network, features=features)[0]

    def loss_terms(self, frames: torch.Tensor, states: torch.Tensor | None, actions: torch.Tensor,
                   generator: torch.Generator | None, noise_samples: int = 1, network: PolicyNetwork | None = None,
                   aux_target: torch.Tensor | None = None,
                   features: bool = False) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(denoising loss of :meth:`loss`, auxiliary-state MSE against ``aux_target`` (B, aux_dim),
        normalised, or None when no target is given); one encoder pass serves both."""
        net = self.network if network is None else network
        cond, aux_pred = net.encode_with_aux(frames, states, features=features)
        aux_loss = None
        if aux_target is not None:
            if aux_pred is None:
                raise SwmctlError("this policy has no auxiliary head (its config has aux_dim 0)")
            aux_loss = F.mse_loss(aux_pred, aux_target)
        b, k = len(actions), int(noise_samples)
        target = actions.repeat_interleave(k, 0)
        cond = cond.repeat_interleave(k, 0)
        noise = torch.randn(target.shape, generator=generator).to(target.device)
        t = torch.randint(0, self.config.num_train_timesteps, (b * k,), generator=generator).to(target.device)
        noisy = self.train_scheduler.add_noise(target, noise, t)
        return F.mse_loss(net.denoise(noisy, t, cond), noise), aux_loss

    # -- sampling --------------------------------------------------------------------------------
    @torch.no_grad()
    def sample(self, obs_frames: np.ndarray, obs_state: Any = None, n: int = 1,
               generator: torch.Generator | None = None) -> np.ndarray:
        """``n`` action chunks (n, horizon, action_dim) in env units for the last observations.

        ``obs_frames``: uint8 (obs_steps, H, W, 3) camera frames at the env's resolution, oldest
        first (one (H, W, 3) frame stands for a just-reset episode). ``obs_state``: the matching
        low-dim states, as an (obs_steps, S) array or a list of per-step mappings / arrays (one
        mapping or vector is repeated). Deterministic for a seeded CPU ``generator``.
        """
        if not isinstance(n, int) or n < 1:
            raise SwmctlError(f"n must be a positive integer, got {n!r}")
        cfg = self.config
        frames = self.frames_tensor(self._check_frames(obs_frames)[None])
        states = self._check_states(obs_state)
        self.network.eval()
        cond = self.network.encode(frames, states).expand(n, -1)
        x = torch.randn((n, cfg.horizon, cfg.action_dim), generator=generator).to(self.device)
        x = ddim_sample(lambda xt, t: self.network.denoise(xt, t, cond), x, self.inference_scheduler)
        actions = self.normalization.action.unnormalize(x.clamp(-1, 1).double()).cpu().numpy()
        return np.clip(actions, cfg.action_low, cfg.action_high).astype(np.float32)

    # -- persistence -----------------------------------------------------------------------------
    def save(self, path: str | os.PathLike, card: Mapping[str, Any] | None = None,
             extra: Callable[[Path], None] | None = None) -> None:
        """Write the checkpoint folder atomically: a temp folder renamed into place, so ``path``
        is always either the old checkpoint or the new one. ``extra(tmp_dir)`` may add files
        (the trainer's resume state) that must stay consistent with these weights."""
        with atomic_dir(path) as tmp:
            meta = {"format": FORMAT_NAME, "version": FORMAT_VERSION, **self.config.to_dict()}
            (tmp / CONFIG).write_text(json.dumps(meta, indent=2) + "\n")
            state = {k: v.detach().cpu().contiguous() for k, v in self.network.state_dict().items()}
            save_file(state, str(tmp / WEIGHTS), metadata={"format": FORMAT_NAME})
            self.normalization.save(tmp)
            info = {**self.info, **(card or {})}
            (tmp / CARD).write_text(model_card(self, info))
            if extra is not None:
                extra(tmp)

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> "DiffusionPolicy":
        """Load a folder written by :meth:`save` (weights from safetensors only, never pickle)."""
        path = Path(path)
        if not (path / CONFIG).is_file() or not (path / WEIGHTS).is_file():
            raise SwmctlError(f"{path} is not a swmctl diffusion-policy checkpoint ({CONFIG} / {WEIGHTS} missing)")
        try:
            meta = json.loads((path / CONFIG).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise SwmctlError(f"cannot read {path / CONFIG}: {e}") from None
        if meta.pop("format", None) != FORMAT_NAME:
            raise SwmctlError(f"{path / CONFIG} is not a diffusion-policy config")
        meta.pop("version", None)
        cfg = PolicyConfig.from_dict(meta)
        network = PolicyNetwork(cfg)
        try:
            state = load_file(str(path / WEIGHTS))
            network.load_state_dict(state, strict=True)
        except (SafetensorError, RuntimeError, OSError) as e:
            raise SwmctlError(f"cannot load the weights in {path / WEIGHTS}: {str(e).splitlines()[0]}") from None
        network.to(device).eval()
        return cls(network, PolicyNormalization.load(path))


def model_card(policy: DiffusionPolicy, info: Mapping[str, Any]) -> str:
    cfg = policy.config
    encoder, frozen = f"GroupNorm ResNet encoder {list(cfg.encoder_channels)}", 0
    if policy.network.precomputes_features:
        encoder = (f"the frozen image encoder of a world model ({cfg.feature_channels} channels, pooled by "
                   f"{cfg.feature_pool}) and a trained {cfg.head_channels}-channel head")
        frozen = sum(p.numel() for p in policy.network.encoder.features.parameters())  # type: ignore[union-attr]
    trained = policy.num_parameters() - frozen
    lines = [f"# swmctl base diffusion policy: {cfg.task} ({cfg.world})", "",
             f"- network: {policy.num_parameters() / 1e6:.2f} M parameters ({trained / 1e6:.2f} M trained); "
             f"{encoder} over {cfg.obs_steps} stacked {cfg.image_size[0]}x{cfg.image_size[1]} frames "
             f"(from {cfg.source_image_size[0]}x{cfg.source_image_size[1]}), ConditionalUnet1D {list(cfg.down_dims)}",
             f"- low-dim state: {', '.join(cfg.state_keys) if cfg.state_dim else 'none'}",
             *([f"- trained with an auxiliary prediction of {', '.join(cfg.aux_state_keys)} from the image "
                "(not read when acting)"] if cfg.aux_dim else []),
             f"- actions: chunks of {cfg.horizon} x {cfg.action_dim}, min-max normalised (normalization.json); "
             f"actions[0] is for the latest observation; clipped to [{cfg.action_low}, {cfg.action_high}]",
             f"- diffusion: DDPM {cfg.num_train_timesteps} steps ({cfg.beta_schedule}, epsilon) for training, "
             f"DDIM {cfg.num_inference_steps} steps for sampling; weights are the EMA",
             "- load: `swmctl.policies.DiffusionPolicy.load(path)`; `sample(obs_frames, obs_state, n, generator)`"]
    for k, v in info.items():
        lines.append(f"- {k}: {v}")
    return "\n".join(lines) + "\n"


class ClosedLoopPolicy:
    """Keeps the last ``obs_steps`` observations of a running episode and proposes chunks.

    Call :meth:`reset` with the first frame of an episode, :meth:`observe` after every env
    step, and :meth:`propose` whenever new actions are needed (e.g. every 4 executed actions).
    The observation history must advance one env step at a time, as in training: observing
    only the frames at which one proposes would feed the policy frames 4 steps apart.
    """

    def __init__(self, policy: DiffusionPolicy):
        self.policy = policy
        self._frames: deque[np.ndarray | None] = deque(maxlen=policy.config.obs_steps)
        self._states: deque[Any] = deque(maxlen=policy.config.obs_steps)

    def reset(self, frame: np.ndarray | None = None, state: StateLike | None = None) -> None:
        """Forget the history; with ``frame`` (and ``state``), start a new episode from it."""
        self._frames.clear()
        self._states.clear()
        if frame is not None:
            self.observe(frame, state)

    def observe(self, frame: np.ndarray | None, state: StateLike | None = None) -> None:
        """Record the observation after an env step (the first one fills the whole history, as
        the training windows repeat an episode's first frame). ``frame`` None: a step whose frame
        was not rendered (the step still advances the history; proposing from it is an error)."""
        cfg = self.policy.config
        if frame is None and not self._frames:
            raise SwmctlError("the first observation of an episode needs its frame")
        f = None if frame is None else np.array(frame, copy=True)  # a renderer may reuse its frame buffer
        s = state_vector(state, cfg.state_keys) if cfg.state_dim and state is not None else None
        if cfg.state_dim and s is None:
            raise SwmctlError(f"this policy reads the low-dim state ({', '.join(cfg.state_keys)}); pass it to observe()")
        if not self._frames:
            for _ in range(cfg.obs_steps):
                self._frames.append(f)
                self._states.append(s)
        else:
            self._frames.append(f)
            self._states.append(s)

    def propose(self, frame: np.ndarray | None = None, state: StateLike | None = None, n: int = 1,
                generator: torch.Generator | None = None) -> np.ndarray:
        """``n`` chunks (n, horizon, action_dim) for the latest observation; ``frame``/``state``,
        when given, are observed first (the frame reached by the last executed action)."""
        if frame is not None:
            self.observe(frame, state)
        frames, states = self.history()
        return self.policy.sample(frames, states, n=n, generator=generator)

    def history(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The last ``obs_steps`` frames, oldest first, and their states (None for an image-only policy)."""
        if not self._frames:
            raise SwmctlError("no observation yet: call reset(frame, state) at the start of an episode")
        if any(f is None for f in self._frames):
            raise SwmctlError(f"the policy reads the last {len(self._frames)} frames, and one of them was not rendered")
        states = np.stack(list(self._states)) if self.policy.config.state_dim else None
        return np.stack(list(self._frames)), states
