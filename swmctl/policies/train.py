"""Training a per-task base diffusion policy from trajectory stores.

A run folder holds ``config.yaml`` (the resolved config, data folders and task), ``log.jsonl``
(one record per evaluation), ``best/`` (the checkpoint with the lowest held-out denoising loss)
and ``last/``, the latest checkpoint plus everything needed to continue exactly where it stopped:
``online.safetensors`` (the raw, non-EMA weights), ``trainer_state.pt`` (optimizer, step, EMA
step, RNG state, elapsed time; plain tensors and numbers, loaded with ``weights_only=True``) and
``split.json`` (the held-out episodes). Keeping the resume state inside ``last/`` means one atomic
folder swap updates weights and state together, so they can never disagree after a crash.

Ctrl-C (or SIGTERM) stops after the current step and writes ``last/``; re-running the same
command resumes from it with nothing lost: the continued run draws the same batches, noise and
augmentations as one that was never interrupted.
"""

from __future__ import annotations

import json
import math
import os
import time
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
import torch.nn.functional as F
import yaml
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from safetensors.torch import load_file, save_file

from swmctl.errors import SwmctlError
from swmctl.policies.config import PolicyConfig, PolicyTrainConfig, world_spec
from swmctl.policies.diffusion import DiffusionPolicy
from swmctl.policies.ema import EMA
from swmctl.policies.networks import PolicyNetwork
from swmctl.policies.normalize import MinMaxNormalizer, PolicyNormalization
from swmctl.policies.windows import EpisodeKey, PolicyData, load_policy_data, select_episodes, split_episodes
from swmctl.utils.io import atomic_path, write_json_atomic
from swmctl.utils.signals import stop_requests
from swmctl.utils.threads import apply_threads

ONLINE = "online.safetensors"
STATE = "trainer_state.pt"
SPLIT = "split.json"
LOG = "log.jsonl"
VAL_MAX_WINDOWS = 256  # held-out windows per evaluation (evenly spaced), to keep evaluations short
VAL_SEED_OFFSET = 7919  # the held-out noise comes from its own generator: evaluating never shifts training


def lr_factor(cfg: PolicyTrainConfig, step: int, elapsed_s: float) -> float:
    """Linear warm-up, then cosine decay to 10%; progress is whichever of the step and wall-clock
    budgets is closer to running out, so a time-limited run still anneals."""
    if step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    t = min(1.0, max(step / cfg.max_steps, elapsed_s / (cfg.max_minutes * 60)))
    return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * t))


def open_run_folder(out_dir: str | "os.PathLike", device: str, threads: int) -> tuple[Path, Path, bool, torch.device]:
    """The common start of every trainer of this package (base policy, IDQL, AVD): the run folder
    checked, whether ``last/`` holds a run to resume, the device, and the torch thread count
    (0: :mod:`swmctl.utils.threads` chooses, 1 thread when another process is busy)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SwmctlError(f"--out {out} exists and is not a folder")
    last_dir = out / "last"
    resuming = (last_dir / STATE).is_file()
    dev = resolve_device(device)
    apply_threads(threads)
    return out, last_dir, resuming, dev


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise SwmctlError("device cuda was asked for but no CUDA GPU is available")
    return torch.device(name)


# --- batches ------------------------------------------------------------------------------------
def random_shift(x: torch.Tensor, pad: int, generator: torch.Generator) -> torch.Tensor:
    """Shift each image of (B, C, h, w) by up to ``pad`` pixels (edge-replicated), DrQ-style."""
    if pad <= 0:
        return x
    b, _, h, w = x.shape
    padded = F.pad(x, (pad, pad, pad, pad), mode="replicate")
    off = torch.randint(0, 2 * pad + 1, (b, 2), generator=generator).tolist()
    return torch.stack([padded[i, :, dy:dy + h, dx:dx + w] for i, (dy, dx) in enumerate(off)])


def make_batch(data: PolicyData, idx: np.ndarray, norm: PolicyNormalization, use_state: bool,
               device: torch.device, shift: int = 0, generator: torch.Generator | None = None,
               features: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """(frames (B, To, 3, h, w) in [0, 1], normalised states (B, To, S) or None, normalised actions).

    With ``features`` (per-frame maps of a frozen encoder, :func:`precompute_features`) the first
    item is those maps instead (B, To, C, h', w'), unaugmented."""
    obs = data.windows.obs[idx]
    if features is not None:
        x = features[torch.from_numpy(obs)].to(device).float()
    else:
        frames = torch.from_numpy(data.frames[obs]).to(device)  # (B, To, h, w, 3) uint8
        b, to, h, w, _ = frames.shape
        x = frames.permute(0, 1, 4, 2, 3).reshape(b, to * 3, h, w).float() / 255.0
        if shift and generator is not None:
            # one shift per window, the same for its frames, so the motion between them is kept
            x = random_shift(x, shift, generator)
        x = x.view(b, to, 3, h, w)
    states = None
    if use_state:
        assert norm.state is not None
        states = norm.state.normalize(torch.from_numpy(data.states[obs]).to(device))
    actions = norm.action.normalize(torch.from_numpy(data.actions[data.windows.act[idx]]).to(device))
    return x, states, actions


def aux_batch(data: PolicyData, idx: np.ndarray, aux_norm: MinMaxNormalizer, device: torch.device) -> torch.Tensor:
    """Normalised auxiliary targets (B, aux_dim) of the windows ``idx``: the privileged state at
    each window's latest observation, the frame the policy acts from."""
    assert data.aux is not None
    return aux_norm.normalize(torch.from_numpy(data.aux[data.windows.obs[idx, -1]]).to(device))


@torch.no_grad()
def precompute_features(network: PolicyNetwork, frames: np.ndarray, device: torch.device,
                        batch_size: int = 256) -> torch.Tensor:
    """The frozen encoder's maps of every uint8 frame (F, h, w, 3): (F, C, h', w') float16 on the
    CPU (half the memory; the head reads them back as float32)."""
    enc = network.encoder
    assert network.precomputes_features
    out = []
    for i in range(0, len(frames), batch_size):
        x = torch.from_numpy(np.ascontiguousarray(frames[i:i + batch_size])).to(device)
        out.append(enc.frame_features(x.permute(0, 3, 1, 2).float() / 255.0).half().cpu())  # type: ignore[operator]
    return torch.cat(out)


def copy_swm_encoder(pcfg: PolicyConfig, swm_path: str) -> tuple[PolicyConfig, dict[str, torch.Tensor]]:
    """The policy config with the world model's encoder width, and that encoder's weights, from
    the world-model run or checkpoint ``swm_path`` (one-line errors for a wrong one)."""
    from dataclasses import replace

    from swmctl.model.commands import resolve_checkpoint
    from swmctl.model.swm import SemanticWorldModel

    path = Path(swm_path)
    if not path.exists():
        raise SwmctlError(f"swm_encoder: {path} does not exist (a world-model run folder or checkpoint)")
    swm = SemanticWorldModel.load(resolve_checkpoint(path))
    if swm.backbone != "embedded":
        raise SwmctlError(f"swm_encoder: {path} is a {swm.backbone} model; only the embedded model's encoder is copied")
    if swm.world != pcfg.world:
        raise SwmctlError(f"swm_encoder: {path} is a {swm.world} model, the policy is for {pcfg.world}")
    if tuple(swm.config.image_size) != tuple(pcfg.image_size):
        raise SwmctlError(f"swm_encoder: {path} reads {tuple(swm.config.image_size)} images, the policy "
                          f"{tuple(pcfg.image_size)}; set model.image_size to the world model's")
    state = {k: v.detach().clone() for k, v in swm.network.image_encoder.state_dict().items()}
    return replace(pcfg, feature_channels=int(swm.config.conv_channels)), state


@torch.no_grad()
def held_out_aux_error(policy: DiffusionPolicy, data: PolicyData, aux_norm: MinMaxNormalizer,
                       batch_size: int = 64, features: torch.Tensor | None = None) -> float:
    """Mean absolute error of the auxiliary prediction on the held-out windows, in the state's own
    units (metres for LangTable block_xy): how well the encoder has learned where things are."""
    policy.network.eval()
    idx = val_indices(len(data.windows))
    errs = []
    for i in range(0, len(idx), batch_size):
        chunk = idx[i:i + batch_size]
        frames, states, _ = make_batch(data, chunk, policy.normalization, policy.config.state_dim > 0, policy.device,
                                       features=features)
        _, pred = policy.network.encode_with_aux(frames, states, features=features is not None)
        assert pred is not None and data.aux is not None
        truth = torch.from_numpy(data.aux[data.windows.obs[chunk, -1]]).to(pred.device)
        errs.append((aux_norm.unnormalize(pred.double()) - truth.double()).abs().mean(1))
    return float(torch.cat(errs).mean())


def val_indices(n: int) -> np.ndarray:
    if n <= VAL_MAX_WINDOWS:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, VAL_MAX_WINDOWS).round().astype(np.int64))


@torch.no_grad()
def held_out_loss(policy: DiffusionPolicy, data: PolicyData, cfg: PolicyTrainConfig, batch_size: int = 64,
                  features: torch.Tensor | None = None) -> float:
    """Denoising loss of ``policy`` on the held-out windows, with the same noise every time
    (its own seeded generator), so evaluations at different steps are directly comparable."""
    policy.network.eval()
    g = torch.Generator().manual_seed(cfg.seed + VAL_SEED_OFFSET)
    idx = val_indices(len(data.windows))
    total, count = 0.0, 0
    for i in range(0, len(idx), batch_size):
        chunk = idx[i:i + batch_size]
        frames, states, actions = make_batch(data, chunk, policy.normalization, policy.config.state_dim > 0,
                                             policy.device, features=features)
        loss = policy.loss(frames, states, actions, g, noise_samples=cfg.val_noise_draws,
                           features=features is not None)
        total += float(loss) * len(chunk)
        count += len(chunk)
    return total / max(count, 1)


# --- run-folder state -----------------------------------------------------------------------------
def _write_config_yaml(out: Path, data_dirs: Sequence[str], task: str, cfg: PolicyTrainConfig) -> None:
    with atomic_path(out / "config.yaml") as tmp:
        tmp.write_text(yaml.safe_dump({"data": list(data_dirs), "task": task, **cfg.to_dict()}, sort_keys=False))


def _keys_json(keys: Sequence[EpisodeKey]) -> list[list[Any]]:
    return [[k.data_dir, k.seed] for k in keys]


_stop_requests = stop_requests  # shared with the world-model trainer (swmctl.utils.signals)


class _ProgressBar:
    def __init__(self, enabled: bool, budget_s: float, max_steps: int, label: str = "train policy"):
        self.enabled, self.budget_s, self.max_steps = enabled, budget_s, max_steps
        self.progress = Progress(TextColumn(f"[bold]{label}"), BarColumn(), TextColumn("{task.fields[info]}"),
                                 TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                                 console=Console(stderr=True)) if enabled else None
        self.task: Any = None

    def __enter__(self) -> "_ProgressBar":
        if self.progress is not None:
            self.progress.__enter__()
            self.task = self.progress.add_task("train", total=self.budget_s, info="")
        return self

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.__exit__(*exc)

    def update(self, r: Mapping[str, Any]) -> None:
        if self.progress is None:
            return
        info = f"step {r['step']} loss {r['loss']:.4f} {r['samples_per_s']:.0f} samples/s"
        if r.get("best_val_loss") is not None:
            info += f" | val {r['val_loss']:.4f} (best {r['best_val_loss']:.4f})"
        if r.get("aux_loss") is not None:
            info += f" aux {r['aux_loss']:.4f}"
        frac = min(1.0, max(r["elapsed_s"] / self.budget_s, r["step"] / self.max_steps))
        self.progress.update(self.task, completed=frac * self.budget_s, info=info)


# --- run set-up -----------------------------------------------------------------------------------
@dataclass
class _RunPlan:
    config: PolicyConfig  # state_dim still 0 for a fresh run: it comes from the data
    train_keys: list[EpisodeKey]
    val_keys: list[EpisodeKey]
    saved: DiffusionPolicy | None  # last/ of the run being resumed
    init: DiffusionPolicy | None = None  # the checkpoint a fresh run starts from (init_from)


def _plan_run(dirs: Sequence[str], task: str, cfg: PolicyTrainConfig, resume_from: Path | None) -> _RunPlan:
    """Which episodes train and which are held out, and the network config (fresh or resumed).

    A resumed run keeps its network (last/config.json; ``model`` options are ignored) and its
    held-out episodes, so its best-checkpoint metric stays comparable.
    """
    world, keys = select_episodes(dirs, task)
    spec = world_spec(world)
    if resume_from is not None:
        saved = DiffusionPolicy.load(resume_from)
        if saved.config.task != task or saved.config.world != world:
            raise SwmctlError(f"{resume_from.parent} is a run for {saved.config.task!r} ({saved.config.world}), "
                              f"not {task!r} ({world})")
        if tuple(saved.config.aux_state_keys) != tuple(cfg.aux_state_keys):
            raise SwmctlError(f"{resume_from.parent} was trained with aux_state_keys "
                              f"{list(saved.config.aux_state_keys)}, not {list(cfg.aux_state_keys)}; "
                              "resume with the same keys or choose another --out")
        try:
            split = json.loads((resume_from / SPLIT).read_text())
            # resolved: the same folder named through a symlink or another working directory
            val_set = {(os.path.realpath(d), int(s)) for d, s in split["val"]}
        except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
            raise SwmctlError(f"cannot read {resume_from / SPLIT}: {e}") from None
        held_out = [(os.path.realpath(k.data_dir), k.seed) in val_set for k in keys]
        val_keys = [k for k, v in zip(keys, held_out) if v]
        train_keys = [k for k, v in zip(keys, held_out) if not v]
        if not val_keys or not train_keys:
            raise SwmctlError(f"the data of {resume_from.parent} changed: its held-out episodes are no longer there")
        return _RunPlan(saved.config, train_keys, val_keys, saved)
    train_keys, val_keys = split_episodes(keys, cfg.val_episodes, cfg.seed)
    if cfg.init_from is not None:
        init = load_init_policy(cfg.init_from, world, task, cfg.aux_state_keys)
        return _RunPlan(init.config, train_keys, val_keys, None, init)
    pcfg = PolicyConfig.from_dict({**PolicyConfig(image_size=spec.image_size).to_dict(), **cfg.model,
                                   "world": world, "task": task, "source_image_size": spec.source_image_size,
                                   "action_dim": spec.action_dim, "action_low": spec.action_low,
                                   "action_high": spec.action_high,
                                   "state_keys": spec.state_keys if cfg.use_state else (),
                                   "aux_state_keys": tuple(cfg.aux_state_keys)})
    pcfg.check()  # bad network options fail before the data is read
    return _RunPlan(pcfg, train_keys, val_keys, None)


def load_init_policy(path: str, world: str, task: str, aux_state_keys: Sequence[str]) -> DiffusionPolicy:
    """The base policy a fresh run starts from (``init_from``), checked against the run's data and
    config: the same world and task (its action normalisation and conditioning are kept), and the
    same auxiliary targets (its auxiliary head is kept)."""
    from swmctl.policies.proposer import resolve_policy_checkpoint

    init = DiffusionPolicy.load(resolve_policy_checkpoint(path))
    if init.config.world != world or init.config.task != task:
        raise SwmctlError(f"init_from {path} is a policy for {init.config.task!r} ({init.config.world}), "
                          f"not {task!r} ({world})")
    if tuple(init.config.aux_state_keys) != tuple(aux_state_keys):
        raise SwmctlError(f"init_from {path} was trained with aux_state_keys {list(init.config.aux_state_keys)}, "
                          f"the config says {list(aux_state_keys)}")
    return init


def _fit_to_data(plan: _RunPlan, train: PolicyData, val: PolicyData) -> tuple[PolicyConfig, PolicyNormalization]:
    """Check the loaded data against the config; a fresh run takes its state size and its
    normalisation from the training episodes, a resumed one keeps its own, and one started from
    a checkpoint (``init_from``) keeps the checkpoint's."""
    pcfg = plan.config
    for d in (train, val):
        if d.actions.shape[1] != pcfg.action_dim:
            raise SwmctlError(f"{pcfg.world} actions have {pcfg.action_dim} dims, the data {d.actions.shape[1]}")
        if d.source_size != tuple(pcfg.source_image_size):
            raise SwmctlError(f"episodes were recorded at {d.source_size[0]}x{d.source_size[1]}, but {pcfg.world} "
                              f"policies take {pcfg.source_image_size[0]}x{pcfg.source_image_size[1]} camera frames")
    kept = plan.saved if plan.saved is not None else plan.init
    if kept is not None:
        if train.states.shape[1] != pcfg.state_dim:
            raise SwmctlError(f"the policy reads {pcfg.state_dim} state dims, the data has {train.states.shape[1]}")
        return pcfg, kept.normalization
    state_dim = int(train.states.shape[1])
    aux_dim = int(train.aux.shape[1]) if train.aux is not None else 0
    pcfg = PolicyConfig.from_dict({**pcfg.to_dict(), "state_dim": state_dim, "aux_dim": aux_dim})
    norm = PolicyNormalization(MinMaxNormalizer.fit(train.actions),
                               MinMaxNormalizer.fit(train.states) if state_dim else None)
    return pcfg, norm


def _restore(last_dir: Path, saved: DiffusionPolicy, network: PolicyNetwork, ema: EMA,
             opt: torch.optim.Optimizer, gen: torch.Generator) -> tuple[int, float, float, int]:
    """Load the online weights, EMA, optimizer and RNG of ``last/``; returns (step, best, elapsed, seen)."""
    try:
        network.load_state_dict(load_file(str(last_dir / ONLINE)))
        st = torch.load(last_dir / STATE, weights_only=True)
        opt.load_state_dict(st["optimizer"])
        gen.set_state(st["rng"])
    except (OSError, RuntimeError, KeyError, ValueError) as e:
        raise SwmctlError(f"cannot resume from {last_dir}: {str(e).splitlines()[0]}") from None
    ema.model.load_state_dict(saved.network.state_dict())
    ema.step = int(st["ema_step"])
    return int(st["step"]), float(st["best"]), float(st["elapsed"]), int(st["seen"])


# --- the loop -------------------------------------------------------------------------------------
def train_policy(data_dirs: Sequence[str | os.PathLike] | str | os.PathLike, task: str, out_dir: str | os.PathLike,
                 config: PolicyTrainConfig | Mapping[str, Any] | None = None, max_minutes: float | None = None,
                 max_steps: int | None = None, seed: int | None = None, progress: bool = True, resume: bool = True,
                 on_log: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Train (or, with ``resume`` and an existing ``out_dir/last``, continue) a base policy for
    ``task`` on the successful episodes of that task in ``data_dirs``; returns a summary.

    ``max_minutes`` / ``max_steps`` / ``seed`` override the config when given. ``on_log`` gets
    the record of every step (evaluation records carry ``val_loss``).
    """
    if isinstance(data_dirs, (str, os.PathLike)):
        data_dirs = [data_dirs]
    dirs = [str(Path(d)) for d in data_dirs]
    if not task or not isinstance(task, str):
        raise SwmctlError("a task is required (e.g. push_red_moon_to_blue_cube): one policy is trained per task")
    if isinstance(config, PolicyTrainConfig):
        base = config.to_dict()
    else:
        base = dict(config or {})
    cfg = PolicyTrainConfig.from_dict({**base, **{k: v for k, v in
                                                 {"max_minutes": max_minutes, "max_steps": max_steps,
                                                  "seed": seed}.items() if v is not None}})
    out, last_dir, resuming, device = open_run_folder(out_dir, cfg.device, cfg.threads)
    if resuming and not resume:
        raise SwmctlError(f"{out} already holds a policy run (last/); resume it or choose another --out")

    plan = _plan_run(dirs, task, cfg, last_dir if resuming else None)
    pcfg, train_keys, val_keys = plan.config, plan.train_keys, plan.val_keys
    status = Console(stderr=True).status(f"loading {len(train_keys) + len(val_keys)} episodes of {task}") \
        if progress else nullcontext()
    with status:
        train_data, val_data = (load_policy_data(keys, pcfg.image_size, pcfg.state_keys, pcfg.obs_steps, pcfg.horizon,
                                                 aux_keys=pcfg.aux_state_keys) for keys in (train_keys, val_keys))
    pcfg, norm = _fit_to_data(plan, train_data, val_data)
    # refitted on a resume from the same training episodes, so it is the same scale
    aux_norm = MinMaxNormalizer.fit(train_data.aux) if train_data.aux is not None else None
    world = pcfg.world

    frozen_encoder = None
    if pcfg.encoder == "swm_features" and plan.saved is None and plan.init is None:  # else the checkpoint's copy
        assert cfg.swm_encoder is not None  # PolicyTrainConfig.check
        pcfg, frozen_encoder = copy_swm_encoder(pcfg, cfg.swm_encoder)
    torch.manual_seed(cfg.seed)  # weight initialisation
    network = PolicyNetwork(pcfg).to(device)
    if plan.init is not None:  # before the EMA copies the network: both start at the checkpoint
        network.load_state_dict(plan.init.network.state_dict())
    if frozen_encoder is not None:
        network.encoder.features.load_state_dict(frozen_encoder)  # type: ignore[union-attr]
    policy = DiffusionPolicy(network, norm)
    ema = EMA(network, cfg.ema_power, cfg.ema_max_decay)
    opt = torch.optim.AdamW(network.parameters(), lr=cfg.lr, betas=tuple(cfg.betas), weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(cfg.seed)
    step, best, elapsed0, seen0 = 0, math.inf, 0.0, 0
    if plan.saved is not None:
        step, best, elapsed0, seen0 = _restore(last_dir, plan.saved, network, ema, opt, gen)
    out.mkdir(parents=True, exist_ok=True)
    _write_config_yaml(out, dirs, task, cfg)
    n_params = policy.num_parameters()
    info = {"data": ", ".join(dirs), "training episodes": len(train_keys), "held-out episodes": len(val_keys),
            "training windows": len(train_data.windows)}
    if cfg.init_from is not None:
        info["fine-tuned from"] = str(cfg.init_from)
    train_feats = val_feats = None
    if network.precomputes_features:  # frozen: once per frame, then every step reads them
        t_feat = time.perf_counter()
        with (Console(stderr=True).status("computing the frozen encoder's features") if progress else nullcontext()):
            train_feats, val_feats = (precompute_features(network, d.frames, device) for d in (train_data, val_data))
        info.update({"encoder": f"frozen image encoder of {cfg.swm_encoder}, features computed once per frame "
                                f"({time.perf_counter() - t_feat:.0f} s), no augmentation"})

    def checkpoint(val: float, improved: bool, elapsed: float, seen: int) -> None:
        card = {**info, "steps": step, "held-out denoising loss": f"{val:.5f}"}
        ema_policy = DiffusionPolicy(ema.model, norm, card)
        if improved:
            ema_policy.save(out / "best")

        def resume_state(tmp: Path) -> None:
            save_file({k: v.detach().cpu().contiguous() for k, v in network.state_dict().items()}, str(tmp / ONLINE))
            torch.save({"optimizer": opt.state_dict(), "step": step, "best": best, "elapsed": elapsed, "seen": seen,
                        "ema_step": ema.step, "rng": gen.get_state()}, tmp / STATE)
            write_json_atomic(tmp / SPLIT, {"train": _keys_json(train_keys), "val": _keys_json(val_keys)})

        ema_policy.save(out / "last", extra=resume_state)

    budget = cfg.max_minutes * 60
    t_start = time.perf_counter()
    train_time = 0.0
    seen = seen0
    losses: list[float] = []
    record: dict[str, Any] = {}
    val = math.nan
    saved_step = step  # the step last/ holds

    def evaluate(elapsed: float) -> None:
        """Held-out loss of the EMA weights; best/ when it improved, last/ always; a log line."""
        nonlocal val, best, losses, saved_step
        ema_policy = DiffusionPolicy(ema.model, norm)
        val = held_out_loss(ema_policy, val_data, cfg, features=val_feats)
        if aux_norm is not None:
            record["val_aux_error"] = held_out_aux_error(ema_policy, val_data, aux_norm, features=val_feats)
        improved = val < best
        best = min(best, val)
        checkpoint(val, improved, elapsed, seen)
        saved_step = step
        record.update({"step": step, "elapsed_s": elapsed, "val_loss": val, "best_val_loss": best})
        if losses:
            record["loss"] = float(np.mean(losses))
        losses = []
        with open(out / LOG, "a") as f:
            f.write(json.dumps(record) + "\n")

    interrupted = False
    with _stop_requests() as stop_requested, _ProgressBar(progress, budget, cfg.max_steps) as bar:
        while step < cfg.max_steps and elapsed0 + (time.perf_counter() - t_start) < budget:
            if stop_requested():
                interrupted = True
                break
            t0 = time.perf_counter()
            network.train()
            lr = cfg.lr * lr_factor(cfg, step, elapsed0 + t0 - t_start)
            for group in opt.param_groups:
                group["lr"] = lr
            # batch indices, augmentation, noise and timesteps all come from ``gen``, whose state
            # is checkpointed: a resumed run continues the very same random stream
            idx = torch.randint(0, len(train_data.windows), (cfg.batch_size,), generator=gen).numpy()
            frames, states, actions = make_batch(train_data, idx, norm, pcfg.state_dim > 0, device,
                                                 cfg.random_shift, gen, features=train_feats)
            aux_target = aux_batch(train_data, idx, aux_norm, device) if aux_norm is not None else None
            loss, aux_loss = policy.loss_terms(frames, states, actions, gen, noise_samples=cfg.noise_samples,
                                               aux_target=aux_target, features=train_feats is not None)
            total = loss if aux_loss is None else loss + cfg.aux_weight * aux_loss
            opt.zero_grad(set_to_none=True)
            total.backward()
            if cfg.grad_clip:
                torch.nn.utils.clip_grad_norm_(network.parameters(), cfg.grad_clip)
            opt.step()
            ema.update(network)
            step += 1
            seen += cfg.batch_size
            losses.append(loss.item())
            train_time += time.perf_counter() - t0
            elapsed = elapsed0 + time.perf_counter() - t_start
            record = {"step": step, "loss": losses[-1], "lr": lr, "samples_per_s": (seen - seen0) / train_time,
                      "epoch": seen / len(train_data.windows), "elapsed_s": elapsed}
            if aux_loss is not None:
                record["aux_loss"] = aux_loss.item()
            if step % cfg.eval_every == 0 or step >= cfg.max_steps or elapsed >= budget:
                evaluate(elapsed)
            if on_log is not None:
                on_log(record)
            bar.update(record)
        if step != saved_step:  # stopped by a signal, or the clock ran out between two checks
            evaluate(elapsed0 + time.perf_counter() - t_start)
    return {"out": str(out), "task": task, "world": world, "step": step,
            "elapsed_s": elapsed0 + time.perf_counter() - t_start, "samples_per_s": record.get("samples_per_s", 0.0),
            "train_loss": record.get("loss"), "val_loss": None if math.isnan(val) else val,
            "best_val_loss": None if math.isinf(best) else best, "val_aux_error": record.get("val_aux_error"),
            "episodes": len(train_keys),
            "val_episodes": len(val_keys), "windows": len(train_data.windows), "parameters": n_params,
            "interrupted": interrupted, "best": str(out / "best"), "last": str(out / "last"), "device": str(device)}
