"""Training IDQL: behaviour cloning of a diffusion policy plus IQL critics, one step each per batch.

A run folder holds ``config.yaml``, ``log.jsonl`` (training and held-out losses per evaluation)
and ``last/``: the agent (EMA behaviour policy, Q, target Q, V) plus the resume state
(``online.safetensors`` with the raw behaviour weights, ``trainer_state.pt`` with the three
optimizers, step, EMA step and RNG, ``split.json``). As with the base policy, one atomic folder
swap writes weights and resume state together, and a re-run continues the same random stream.
IQL has no held-out metric that picks a best agent, so there is no ``best/``: the held-out BC and
TD losses are logged for judging convergence.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
import torch.nn.functional as F
import yaml
from safetensors.torch import load_file, save_file

from swmctl.errors import SwmctlError
from swmctl.policies.config import PolicyConfig, PolicyTrainConfig, world_spec
from swmctl.policies.diffusion import DiffusionPolicy
from swmctl.policies.ema import EMA
from swmctl.policies.idql import IDQLConfig, IDQLPolicy, expectile_loss, polyak_update, td_target
from swmctl.policies.idql_data import Transitions, build_transitions, world_episodes
from swmctl.policies.normalize import MinMaxNormalizer, PolicyNormalization
from swmctl.policies.train import (LOG, ONLINE, SPLIT, STATE, _keys_json, _ProgressBar, _stop_requests, aux_batch,
                                   held_out_loss, lr_factor, make_batch, open_run_folder, val_indices)
from swmctl.policies.windows import PolicyData, load_policy_data, resumed_split, split_episodes
from swmctl.utils.io import atomic_path, write_json_atomic


@dataclass
class IDQLTrainConfig(PolicyTrainConfig):
    """A base-policy run's options plus IQL's (the public IDQL code's defaults)."""

    gamma: float = 0.99  # per chunk transition
    expectile: float = 0.7
    tau: float = 0.005  # Polyak rate of the target critic
    critic_lr: float = 3e-4
    critic_batch_size: int = 64
    critic_hidden: int = 256
    critic_layers: int = 3
    num_samples: int = 16

    def check(self) -> None:
        super().check()
        if not 0 <= self.gamma <= 1 or not 0 < self.expectile < 1 or not 0 < self.tau <= 1:
            raise SwmctlError("gamma must be in [0, 1], expectile in (0, 1) and tau in (0, 1]")
        for name in ("critic_batch_size", "critic_hidden", "critic_layers", "num_samples"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise SwmctlError(f"{name} must be an integer >= 1, got {v!r}")
        if not (isinstance(self.critic_lr, (int, float)) and self.critic_lr > 0):
            raise SwmctlError(f"critic_lr must be a positive number, got {self.critic_lr!r}")


def critic_batch(data: PolicyData, tr: Transitions, idx: np.ndarray, norm: PolicyNormalization,
                 use_state: bool, device: torch.device) -> dict[str, torch.Tensor | None]:
    """Frames (B, 3, h, w) in [0, 1] of s_t and s_t', their states, the normalised chunks, r, done."""
    def frames(i: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(data.frames[i]).to(device).permute(0, 3, 1, 2).float() / 255.0

    def states(i: np.ndarray) -> torch.Tensor | None:
        if not use_state:
            return None
        assert norm.state is not None
        return norm.state.normalize(torch.from_numpy(data.states[i]).to(device))

    f, nf = tr.frame[idx], tr.next_frame[idx]
    chunk = norm.action.normalize(torch.from_numpy(data.actions[data.windows.act[tr.window[idx]]]).to(device))
    return {"frame": frames(f), "state": states(f), "next_frame": frames(nf), "next_state": states(nf),
            "chunk": chunk, "reward": torch.from_numpy(tr.reward[idx]).to(device),
            "done": torch.from_numpy(tr.done[idx]).to(device)}


def critic_losses(agent: IDQLPolicy, b: Mapping[str, Any], gamma: float, expectile: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(V loss, Q loss) of IQL: V by expectile regression toward min(Q1, Q2) of the target critic,
    both Qs toward r + gamma * (1 - done) * V(s')."""
    with torch.no_grad():
        q_t = agent.q_target(b["frame"], b["state"], b["chunk"]).min(-1).values
        target = td_target(b["reward"], b["done"], agent.v(b["next_frame"], b["next_state"]), gamma)
    v_loss = expectile_loss(q_t - agent.v(b["frame"], b["state"]), expectile)
    q = agent.q(b["frame"], b["state"], b["chunk"])
    q_loss = F.mse_loss(q[:, 0], target) + F.mse_loss(q[:, 1], target)
    return v_loss, q_loss


@torch.no_grad()
def held_out_critic(agent: IDQLPolicy, data: PolicyData, tr: Transitions, cfg: IDQLTrainConfig) -> dict[str, float]:
    """Held-out V and Q losses and the mean Q of chunks that reach success vs those that do not."""
    for m in (agent.q, agent.v):
        m.eval()
    idx = val_indices(len(tr))
    b = critic_batch(data, tr, idx, agent.behaviour.normalization, agent.config.policy.state_dim > 0, agent.device)
    v_loss, q_loss = critic_losses(agent, b, cfg.gamma, cfg.expectile)
    q = agent.q(b["frame"], b["state"], b["chunk"]).min(-1).values
    succ = b["reward"] > 0
    return {"val_v_loss": float(v_loss), "val_q_loss": float(q_loss),
            "val_q_success": float(q[succ].mean()) if succ.any() else None,
            "val_q_other": float(q[~succ].mean()) if (~succ).any() else None}


def _fresh_config(world: str, task: str, cfg: IDQLTrainConfig, state_dim: int, aux_dim: int) -> IDQLConfig:
    spec = world_spec(world)
    pcfg = PolicyConfig.from_dict({**PolicyConfig(image_size=spec.image_size, horizon=8).to_dict(), **cfg.model,
                                   "world": world, "task": task, "source_image_size": spec.source_image_size,
                                   "action_dim": spec.action_dim, "action_low": spec.action_low,
                                   "action_high": spec.action_high,
                                   "state_keys": spec.state_keys if cfg.use_state else (), "state_dim": state_dim,
                                   "aux_state_keys": tuple(cfg.aux_state_keys), "aux_dim": aux_dim})
    icfg = IDQLConfig(pcfg, cfg.critic_hidden, cfg.critic_layers, cfg.num_samples)
    icfg.check()
    return icfg


def train_idql(data_dirs: Sequence[str | os.PathLike], task: str, out_dir: str | os.PathLike,
               config: IDQLTrainConfig | Mapping[str, Any] | None = None, progress: bool = True,
               on_log: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Train (or continue, when ``out_dir/last`` holds a run) an IDQL agent for ``task``."""
    cfg = config if isinstance(config, IDQLTrainConfig) else IDQLTrainConfig.from_dict(dict(config or {}))
    if not task:
        raise SwmctlError("a task is required: IDQL's rewards are one task's success")
    dirs = [str(Path(d)) for d in data_dirs]
    out, last_dir, resuming, device = open_run_folder(out_dir, cfg.device, cfg.threads)
    world, keys, steps = world_episodes(dirs, task)
    spec = world_spec(world)
    saved: IDQLPolicy | None = None
    by_key = dict(zip(keys, steps))
    if resuming:
        saved = IDQLPolicy.load(last_dir)
        if saved.config.policy.task != task or saved.config.policy.world != world:
            raise SwmctlError(f"{out} is an IDQL run for {saved.config.policy.task!r}, not {task!r}")
        if tuple(saved.config.policy.aux_state_keys) != tuple(cfg.aux_state_keys):
            raise SwmctlError(f"{out} was trained with aux_state_keys {list(saved.config.policy.aux_state_keys)}, "
                              f"not {list(cfg.aux_state_keys)}; resume with the same keys or choose another --out")
        train_keys, val_keys = resumed_split(last_dir / SPLIT, keys)
    else:
        train_keys, val_keys = split_episodes(keys, cfg.val_episodes, cfg.seed)
    state_keys = spec.state_keys if cfg.use_state else ()
    pol_image = saved.config.policy.image_size if saved else tuple(PolicyConfig.from_dict(
        {**PolicyConfig(image_size=spec.image_size).to_dict(), **cfg.model}).image_size)
    horizon = saved.config.policy.horizon if saved else int(cfg.model.get("horizon", 8))
    obs_steps = saved.config.policy.obs_steps if saved else int(cfg.model.get("obs_steps", 2))
    # the base policy's auxiliary target (aux_state_keys), so the behaviour policy gets the base's recipe
    aux_keys = tuple(cfg.aux_state_keys)
    train_data, val_data = (load_policy_data(k, pol_image, state_keys, obs_steps, horizon, aux_keys=aux_keys)
                            for k in (train_keys, val_keys))
    aux_norm = MinMaxNormalizer.fit(train_data.aux) if train_data.aux is not None else None
    train_tr = build_transitions(train_data, [by_key[k] for k in train_keys], horizon)
    val_tr = build_transitions(val_data, [by_key[k] for k in val_keys], horizon)
    if not len(train_tr):
        raise SwmctlError(f"every training episode starts in success of {task!r}: no transitions to learn from")

    if saved is not None:
        norm, icfg = saved.behaviour.normalization, saved.config
    else:
        norm = PolicyNormalization(MinMaxNormalizer.fit(train_data.actions),
                                   MinMaxNormalizer.fit(train_data.states) if state_keys else None)
        icfg = _fresh_config(world, task, cfg, int(train_data.states.shape[1]),
                             int(train_data.aux.shape[1]) if train_data.aux is not None else 0)
    torch.manual_seed(cfg.seed)
    agent = IDQLPolicy.build(icfg, norm)
    for m in agent.modules().values():
        m.to(device)
    actor = agent.behaviour.network
    ema = EMA(actor, cfg.ema_power, cfg.ema_max_decay)
    opts = {"actor": torch.optim.AdamW(actor.parameters(), lr=cfg.lr, betas=tuple(cfg.betas),
                                       weight_decay=cfg.weight_decay),
            "q": torch.optim.Adam(agent.q.parameters(), lr=cfg.critic_lr),
            "v": torch.optim.Adam(agent.v.parameters(), lr=cfg.critic_lr)}
    gen = torch.Generator().manual_seed(cfg.seed)
    step, elapsed0 = 0, 0.0
    if saved is not None:
        try:
            actor.load_state_dict(load_file(str(last_dir / ONLINE)))
            for name in ("q", "q_target", "v"):
                agent.modules()[name].load_state_dict(saved.modules()[name].state_dict())
            ema.model.load_state_dict(saved.behaviour.network.state_dict())
            st = torch.load(last_dir / STATE, weights_only=True)
            for k, o in opts.items():
                o.load_state_dict(st["optimizers"][k])
            gen.set_state(st["rng"])
            step, elapsed0, ema.step = int(st["step"]), float(st["elapsed"]), int(st["ema_step"])
        except (OSError, RuntimeError, KeyError, ValueError) as e:
            raise SwmctlError(f"cannot resume from {last_dir}: {str(e).splitlines()[0]}") from None
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "config.yaml") as tmp:
        tmp.write_text(yaml.safe_dump({"data": dirs, "task": task, **cfg.to_dict()}, sort_keys=False))
    use_state = icfg.policy.state_dim > 0
    info = {"data": ", ".join(dirs), "training episodes": len(train_keys), "held-out episodes": len(val_keys),
            "training transitions": len(train_tr), "successful transitions": int(train_tr.reward.sum()),
            "gamma": cfg.gamma, "expectile": cfg.expectile, "tau": cfg.tau}

    def checkpoint(elapsed: float, record: dict[str, Any]) -> None:
        ema_agent = IDQLPolicy(icfg, DiffusionPolicy(ema.model, norm), agent.q, agent.q_target, agent.v, info)

        def resume_state(tmp: Path) -> None:
            save_file({k: v.detach().cpu().contiguous() for k, v in actor.state_dict().items()}, str(tmp / ONLINE))
            torch.save({"optimizers": {k: o.state_dict() for k, o in opts.items()}, "step": step, "elapsed": elapsed,
                        "ema_step": ema.step, "rng": gen.get_state()}, tmp / STATE)
            write_json_atomic(tmp / SPLIT, {"train": _keys_json(train_keys), "val": _keys_json(val_keys)})

        ema_agent.save(last_dir, card={"steps": step}, extra=resume_state)

    budget = cfg.max_minutes * 60
    t_start = time.perf_counter()
    step0 = step  # a resumed run's rate counts this process's steps only
    window: dict[str, list[float]] = {"bc_loss": [], "v_loss": [], "q_loss": [], "aux_loss": []}
    record: dict[str, Any] = {}
    saved_step = step

    def evaluate(elapsed: float) -> None:
        nonlocal saved_step
        val = {"val_bc_loss": held_out_loss(DiffusionPolicy(ema.model, norm), val_data, cfg)}
        val.update(held_out_critic(agent, val_data, val_tr, cfg) if len(val_tr) else {})
        record.update({"step": step, "elapsed_s": elapsed, **{k: float(np.mean(v)) for k, v in window.items() if v},
                       **val})
        for v in window.values():
            v.clear()
        checkpoint(elapsed, record)
        saved_step = step
        with open(out / LOG, "a") as f:
            f.write(json.dumps(record) + "\n")

    interrupted = False
    n_train = len(train_data.windows)
    with _stop_requests() as stop_requested, _ProgressBar(progress, budget, cfg.max_steps, "train IDQL") as bar:
        while step < cfg.max_steps and elapsed0 + (time.perf_counter() - t_start) < budget:
            if stop_requested():
                interrupted = True
                break
            for m in (actor, agent.q, agent.v):
                m.train()
            frac = lr_factor(cfg, step, elapsed0 + time.perf_counter() - t_start)
            opts["actor"].param_groups[0]["lr"] = cfg.lr * frac
            # behaviour cloning on every window (the behaviour policy models all of the data)
            idx = torch.randint(0, n_train, (cfg.batch_size,), generator=gen).numpy()
            frames, states, actions = make_batch(train_data, idx, norm, use_state, device, cfg.random_shift, gen)
            aux_target = aux_batch(train_data, idx, aux_norm, device) if aux_norm is not None else None
            bc, aux_loss = agent.behaviour.loss_terms(frames, states, actions, gen, noise_samples=cfg.noise_samples,
                                                      network=actor, aux_target=aux_target)
            actor_loss = bc if aux_loss is None else bc + cfg.aux_weight * aux_loss
            # IQL on the labelled transitions
            cidx = torch.randint(0, len(train_tr), (cfg.critic_batch_size,), generator=gen).numpy()
            b = critic_batch(train_data, train_tr, cidx, norm, use_state, device)
            v_loss, q_loss = critic_losses(agent, b, cfg.gamma, cfg.expectile)
            for name, loss, params in (("actor", actor_loss, actor.parameters()), ("v", v_loss, agent.v.parameters()),
                                       ("q", q_loss, agent.q.parameters())):
                opts[name].zero_grad(set_to_none=True)
                loss.backward()
                if cfg.grad_clip:
                    torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
                opts[name].step()
            polyak_update(agent.q_target, agent.q, cfg.tau)
            ema.update(actor)
            step += 1
            for k, v in (("bc_loss", bc), ("v_loss", v_loss), ("q_loss", q_loss), ("aux_loss", aux_loss)):
                if v is not None:
                    window[k].append(v.item())
            elapsed = elapsed0 + time.perf_counter() - t_start
            rec = {"step": step, "elapsed_s": elapsed, "loss": window["bc_loss"][-1],
                   "samples_per_s": (step - step0) * cfg.batch_size / max(time.perf_counter() - t_start, 1e-9),
                   "v_loss": window["v_loss"][-1], "q_loss": window["q_loss"][-1]}
            if step % cfg.eval_every == 0 or step >= cfg.max_steps or elapsed >= budget:
                evaluate(elapsed)
                rec.update({"val_loss": record.get("val_bc_loss"), "best_val_loss": None})
            if on_log is not None:
                on_log(rec)
            bar.update(rec)
        if step != saved_step:
            evaluate(elapsed0 + time.perf_counter() - t_start)
    return {"out": str(out), "task": task, "world": world, "step": step,
            "elapsed_s": elapsed0 + time.perf_counter() - t_start, "episodes": len(train_keys),
            "val_episodes": len(val_keys), "transitions": len(train_tr), "successes": int(train_tr.reward.sum()),
            "last_record": dict(record), "parameters": agent.num_parameters(), "interrupted": interrupted,
            "last": str(last_dir)}
