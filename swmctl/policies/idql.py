"""IDQL (Hansen-Estruch et al. 2023): a diffusion behaviour policy reweighted by IQL critics.

The behaviour policy is the base :class:`~swmctl.policies.diffusion.DiffusionPolicy` (same
encoder and ConditionalUnet1D) over chunks of 8 actions. The critics are IQL's, conditioned on the
current observation only (one frame at the policy's resolution + the low-dim state), as the
paper's baseline: two Q(s, a_chunk) heads with a Polyak-averaged target copy, and an expectile
value V(s). Acting samples N chunks from the behaviour policy and executes the one whose
min(Q1, Q2) under the target critic is highest (IDQL's default selection).

The checkpoint folder holds ``config.json`` (format ``swmctl-idql``), ``model.safetensors``
(``actor.*`` EMA behaviour weights, ``q.*``, ``q_target.*``, ``v.*``), ``normalization.json``
and a model card; it is written atomically and read without pickle.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import torch
import torch.nn as nn
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from swmctl.errors import SwmctlError
from swmctl.policies.config import PolicyConfig
from swmctl.policies.diffusion import DiffusionPolicy
from swmctl.policies.networks import ObsEncoder, PolicyNetwork
from swmctl.policies.normalize import PolicyNormalization
from swmctl.utils.io import atomic_dir

FORMAT_NAME = "swmctl-idql"
FORMAT_VERSION = 1
CONFIG = "config.json"
WEIGHTS = "model.safetensors"
CARD = "README.md"


@dataclass
class IDQLConfig:
    """The networks of one IDQL agent (the checkpoint's ``config.json``)."""

    policy: PolicyConfig = field(default_factory=lambda: PolicyConfig(horizon=8))
    critic_hidden: int = 256  # the paper's critic width
    critic_layers: int = 3  # hidden layers of each Q / V head
    num_samples: int = 16  # chunks sampled per action choice (see docs/baselines.md for why 16 on a CPU)

    def check(self) -> None:
        self.policy.check()
        if self.critic_hidden < 1 or self.critic_layers < 1 or self.num_samples < 1:
            raise SwmctlError("critic_hidden, critic_layers and num_samples must be >= 1")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["policy"] = self.policy.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "IDQLConfig":
        known = {"policy", "critic_hidden", "critic_layers", "num_samples"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise SwmctlError(f"unknown IDQL option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        kw = dict(d)
        kw["policy"] = PolicyConfig.from_dict(kw.get("policy", PolicyConfig(horizon=8).to_dict()))
        return cls(**kw)


# --- IQL losses and updates ---------------------------------------------------------------------
def expectile_weights(diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """|expectile - 1(diff < 0)|: residuals above the value count ``expectile``, below ``1 - expectile``."""
    return torch.where(diff > 0, torch.full_like(diff, expectile), torch.full_like(diff, 1.0 - expectile))


def expectile_loss(diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """IQL's asymmetric L2 on ``diff = Q - V``; expectile 0.5 is half the MSE."""
    return (expectile_weights(diff, expectile) * diff.pow(2)).mean()


def td_target(reward: torch.Tensor, done: torch.Tensor, v_next: torch.Tensor, gamma: float) -> torch.Tensor:
    """r + gamma * (1 - done) * V(s'): the regression target of both Qs."""
    return reward + gamma * (1.0 - done) * v_next


@torch.no_grad()
def polyak_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """target <- (1 - tau) * target + tau * online, parameter by parameter."""
    for t, o in zip(target.parameters(), online.parameters()):
        t.lerp_(o, tau)


def select_best(chunks: torch.Tensor, q: torch.Tensor) -> tuple[torch.Tensor, int]:
    """The chunk of (N, T, A) with the highest of the (N,) Q values, and its index."""
    if len(chunks) != len(q) or q.ndim != 1 or len(q) == 0:
        raise SwmctlError(f"need one Q value per chunk, got {tuple(q.shape)} for {len(chunks)} chunks")
    i = int(torch.argmax(q))
    return chunks[i], i


# --- critics --------------------------------------------------------------------------------------
def mlp(d_in: int, hidden: int, layers: int, d_out: int) -> nn.Sequential:
    mods: list[nn.Module] = []
    for i in range(layers):
        mods += [nn.Linear(d_in if i == 0 else hidden, hidden), nn.LayerNorm(hidden), nn.Mish()]
    mods.append(nn.Linear(hidden, d_out))
    return nn.Sequential(*mods)


def critic_encoder(cfg: IDQLConfig) -> ObsEncoder:
    """The policy's image encoder over one frame: the critics see the current observation only."""
    return ObsEncoder(replace(cfg.policy, obs_steps=1))


class QNetwork(nn.Module):
    """Two Q heads on a shared observation encoding: (frame, state, normalised chunk) -> (B, 2).

    Sharing the encoder halves the critic's image cost on a CPU; the heads are still trained
    independently, which is what the min over two Qs needs."""

    def __init__(self, cfg: IDQLConfig):
        super().__init__()
        pc = cfg.policy
        self.encoder = critic_encoder(cfg)
        d = pc.obs_feature_dim + pc.state_dim + pc.horizon * pc.action_dim
        self.heads = nn.ModuleList([mlp(d, cfg.critic_hidden, cfg.critic_layers, 1) for _ in range(2)])

    def encode(self, frame: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        """frame (B, 3, h, w) in [0, 1], state (B, S) normalised or None -> (B, F)."""
        f = self.encoder(frame[:, None])
        return f if state is None else torch.cat([f, state], -1)

    def heads_on(self, feats: torch.Tensor, chunk: torch.Tensor) -> torch.Tensor:
        x = torch.cat([feats, chunk.flatten(1)], -1)
        return torch.cat([h(x) for h in self.heads], -1)

    def forward(self, frame: torch.Tensor, state: torch.Tensor | None, chunk: torch.Tensor) -> torch.Tensor:
        return self.heads_on(self.encode(frame, state), chunk)


class VNetwork(nn.Module):
    """V(s): (frame, state) -> (B,)."""

    def __init__(self, cfg: IDQLConfig):
        super().__init__()
        pc = cfg.policy
        self.encoder = critic_encoder(cfg)
        self.head = mlp(pc.obs_feature_dim + pc.state_dim, cfg.critic_hidden, cfg.critic_layers, 1)

    def forward(self, frame: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        f = self.encoder(frame[:, None])
        if state is not None:
            f = torch.cat([f, state], -1)
        return self.head(f)[:, 0]


# --- the agent ------------------------------------------------------------------------------------
class IDQLPolicy:
    """Behaviour policy + critics; :meth:`act` returns the highest-Q of N sampled chunks."""

    def __init__(self, config: IDQLConfig, behaviour: DiffusionPolicy, q: QNetwork, q_target: QNetwork,
                 v: VNetwork, info: Mapping[str, Any] | None = None):
        if behaviour.config != config.policy:
            raise SwmctlError("the behaviour policy's config differs from the IDQL config")
        self.config, self.behaviour, self.q, self.q_target, self.v = config, behaviour, q, q_target, v
        self.info = dict(info or {})

    @classmethod
    def build(cls, config: IDQLConfig, normalization: PolicyNormalization) -> "IDQLPolicy":
        """Fresh networks (initialised from torch's global RNG); the target starts as a copy of Q."""
        config.check()
        behaviour = DiffusionPolicy(PolicyNetwork(config.policy), normalization)
        q = QNetwork(config)
        q_target = QNetwork(config)
        q_target.load_state_dict(q.state_dict())
        return cls(config, behaviour, q, q_target.requires_grad_(False), VNetwork(config))

    @property
    def device(self) -> torch.device:
        return self.behaviour.device

    def modules(self) -> dict[str, nn.Module]:
        return {"actor": self.behaviour.network, "q": self.q, "q_target": self.q_target, "v": self.v}

    def num_parameters(self) -> dict[str, int]:
        return {k: sum(p.numel() for p in m.parameters()) for k, m in self.modules().items()}

    # -- acting ----------------------------------------------------------------------------------
    @torch.no_grad()
    def chunk_q(self, frame: np.ndarray, obs_state: Any, chunks: np.ndarray) -> torch.Tensor:
        """min(Q1, Q2) of the target critic for raw (N, T, A) chunks at one camera frame: (N,)."""
        pol = self.behaviour
        x = pol.frames_tensor(np.asarray(frame)[None, None])[:, 0]  # (1, 3, h, w)
        st = pol._check_states(obs_state)
        st = None if st is None else st[:, -1]  # the current step's state only
        a = pol.normalization.action.normalize(torch.from_numpy(np.asarray(chunks, np.float32)).to(self.device).double())
        self.q_target.eval()
        feats = self.q_target.encode(x, st).expand(len(a), -1)
        return self.q_target.heads_on(feats, a.float()).min(-1).values

    @torch.no_grad()
    def act(self, obs_frames: np.ndarray, obs_state: Any = None, n: int | None = None,
            generator: torch.Generator | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(best chunk (T, A), Q of every sample (N,), the samples (N, T, A)) for the last observations
        (the behaviour policy's inputs; the critic reads the latest frame and state)."""
        n = self.config.num_samples if n is None else int(n)
        chunks = self.behaviour.sample(obs_frames, obs_state, n=n, generator=generator)
        frames = self.behaviour._check_frames(obs_frames)
        q = self.chunk_q(frames[-1], obs_state, chunks)
        best, _ = select_best(torch.from_numpy(chunks), q.cpu())
        return best.numpy(), q.cpu().numpy(), chunks

    # -- persistence -----------------------------------------------------------------------------
    def save(self, path: str | os.PathLike, card: Mapping[str, Any] | None = None,
             extra: Callable[[Path], None] | None = None) -> None:
        """Write the checkpoint folder atomically; ``extra(tmp)`` may add the trainer's resume state."""
        with atomic_dir(path) as tmp:
            meta = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "world": self.config.policy.world,
                    "task": self.config.policy.task, **self.config.to_dict()}
            (tmp / CONFIG).write_text(json.dumps(meta, indent=2) + "\n")
            state = {f"{name}.{k}": v.detach().cpu().contiguous()
                     for name, m in self.modules().items() for k, v in m.state_dict().items()}
            save_file(state, str(tmp / WEIGHTS), metadata={"format": FORMAT_NAME})
            self.behaviour.normalization.save(tmp)
            (tmp / CARD).write_text(model_card(self, {**self.info, **(card or {})}))
            if extra is not None:
                extra(tmp)

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> "IDQLPolicy":
        path = Path(path)
        if not (path / CONFIG).is_file() or not (path / WEIGHTS).is_file():
            raise SwmctlError(f"{path} is not a swmctl IDQL checkpoint ({CONFIG} / {WEIGHTS} missing)")
        try:
            meta = json.loads((path / CONFIG).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise SwmctlError(f"cannot read {path / CONFIG}: {e}") from None
        if meta.pop("format", None) != FORMAT_NAME:
            raise SwmctlError(f"{path / CONFIG} is not an IDQL config")
        for k in ("version", "world", "task"):
            meta.pop(k, None)
        agent = cls.build(IDQLConfig.from_dict(meta), PolicyNormalization.load(path))
        try:
            state = load_file(str(path / WEIGHTS))
            for name, m in agent.modules().items():
                prefix = name + "."
                m.load_state_dict({k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}, strict=True)
        except (SafetensorError, RuntimeError, OSError) as e:
            raise SwmctlError(f"cannot load the weights in {path / WEIGHTS}: {str(e).splitlines()[0]}") from None
        for m in agent.modules().values():
            m.to(device).eval()
        return agent


def model_card(agent: IDQLPolicy, info: Mapping[str, Any]) -> str:
    cfg, pc = agent.config, agent.config.policy
    n = agent.num_parameters()
    lines = [f"# swmctl IDQL baseline: {pc.task} ({pc.world})", "",
             f"- behaviour policy: the base diffusion policy's networks over chunks of {pc.horizon} x {pc.action_dim} "
             f"actions ({n['actor'] / 1e6:.2f} M parameters, EMA weights)",
             f"- critics: two Q heads ({n['q'] / 1e6:.2f} M with their encoder) + a Polyak target, V "
             f"({n['v'] / 1e6:.2f} M); {cfg.critic_layers} x {cfg.critic_hidden} MLPs on one "
             f"{pc.image_size[0]}x{pc.image_size[1]} frame + {', '.join(pc.state_keys) or 'no state'}",
             f"- acting: {cfg.num_samples} behaviour samples, the one with the highest min(Q1, Q2) of the target critic",
             "- load: `swmctl.policies.idql.IDQLPolicy.load(path)`; `act(obs_frames, obs_state, n, generator)`"]
    lines += [f"- {k}: {v}" for k, v in info.items()]
    return "\n".join(lines) + "\n"
