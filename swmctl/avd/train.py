"""Training the AVD model. A run folder holds ``config.yaml``, ``log.jsonl`` (training loss,
held-out denoising loss and held-out PSNR of predicted vs true frames next to the PSNR of simply
repeating the current frame) and ``last/``: the model plus its resume state (``trainer_state.pt``:
optimizer, step, RNG, elapsed time; ``split.json``), swapped in atomically. Re-running the same
command continues the same random stream."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
import yaml

from swmctl.avd.config import IMAGE_SIZES, AVDConfig, AVDTrainConfig
from swmctl.avd.data import PairData, all_episodes, load_pairs
from swmctl.avd.model import AVDModel, to_uint8, to_unit
from swmctl.errors import SwmctlError
from swmctl.policies.config import world_spec
from swmctl.policies.train import (LOG, SPLIT, STATE, VAL_SEED_OFFSET, _keys_json, _ProgressBar, _stop_requests,
                                   lr_factor, open_run_folder, val_indices)
from swmctl.policies.windows import resumed_split, split_episodes
from swmctl.utils.io import atomic_path, write_json_atomic


def batch(model: AVDModel, data: PairData, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    dev = model.device
    ctx = to_unit(torch.from_numpy(data.frames[data.context[idx]]).to(dev))
    tgt = to_unit(torch.from_numpy(data.targets(idx)).to(dev))
    return ctx, tgt, model.normalize_actions(torch.from_numpy(data.chunks(idx)).to(dev))


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """Mean PSNR (dB) over frames of two uint8 (N, h, w, 3) arrays."""
    mse = ((a.astype(np.float64) - b.astype(np.float64)) ** 2).reshape(len(a), -1).mean(1)
    return float(np.mean(10 * np.log10(255.0 ** 2 / np.maximum(mse, 1e-10))))


@torch.no_grad()
def held_out(model: AVDModel, data: PairData, cfg: AVDTrainConfig) -> dict[str, float]:
    """Denoising loss on (up to 256) held-out pairs with fixed noise, and PSNR on a few predictions."""
    model.network.eval()
    g = torch.Generator().manual_seed(cfg.seed + VAL_SEED_OFFSET)
    idx = val_indices(len(data))
    losses = [float(model.loss(*batch(model, data, idx[i:i + 32]), g)) * len(idx[i:i + 32])
              for i in range(0, len(idx), 32)]
    few = idx[np.linspace(0, len(idx) - 1, min(cfg.psnr_pairs, len(idx))).round().astype(int)]
    ctx, _, acts = batch(model, data, few)
    pred = model.denoise(ctx, acts, torch.Generator().manual_seed(cfg.seed))
    return {"val_loss": sum(losses) / len(idx), "val_psnr": psnr(to_uint8(pred), data.targets(few)),
            "val_psnr_copy": psnr(data.frames[data.context[few]], data.targets(few))}


def train_avd(data_dirs: Sequence[str | os.PathLike], out_dir: str | os.PathLike,
              config: AVDTrainConfig | Mapping[str, Any] | None = None, progress: bool = True,
              on_log: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Train (or continue, when ``out_dir/last`` holds a run) an AVD model on every episode of ``data_dirs``."""
    cfg = config if isinstance(config, AVDTrainConfig) else AVDTrainConfig.from_dict(dict(config or {}))
    dirs = [str(Path(d)) for d in data_dirs]
    out, last_dir, resuming, device = open_run_folder(out_dir, cfg.device, cfg.threads)
    world, keys = all_episodes(dirs)
    spec = world_spec(world)
    if resuming:
        saved = AVDModel.load(last_dir)
        if saved.config.world != world:
            raise SwmctlError(f"{out} is an AVD run for {saved.config.world}, the data is {world}")
        train_keys, val_keys = resumed_split(last_dir / SPLIT, keys)
        mcfg = saved.config
    else:
        train_keys, val_keys = split_episodes(keys, cfg.val_episodes, cfg.seed)
        mcfg = AVDConfig.from_dict({**AVDConfig(image_size=IMAGE_SIZES[world]).to_dict(), **cfg.model, "world": world,
                                    "source_image_size": spec.source_image_size, "action_dim": spec.action_dim,
                                    "action_low": spec.action_low, "action_high": spec.action_high})
        mcfg.check()
    train_data = load_pairs(train_keys, tuple(mcfg.image_size), mcfg.chunk)
    val_data = load_pairs(val_keys, tuple(mcfg.image_size), mcfg.chunk)
    if not len(train_data) or not len(val_data):
        raise SwmctlError(f"no episode is longer than the {mcfg.chunk}-action chunk in the training or held-out split")
    if train_data.source_size != tuple(mcfg.source_image_size):
        raise SwmctlError(f"episodes were recorded at {train_data.source_size}, {world} frames are {mcfg.source_image_size}")
    torch.manual_seed(cfg.seed)
    model = AVDModel.build(mcfg)
    model.network.to(device)
    opt = torch.optim.AdamW(model.network.parameters(), lr=cfg.lr, weight_decay=1e-6)
    gen = torch.Generator().manual_seed(cfg.seed)
    step, elapsed0 = 0, 0.0
    if resuming:
        try:
            model.network.load_state_dict(saved.network.state_dict())
            st = torch.load(last_dir / STATE, weights_only=True)
            opt.load_state_dict(st["optimizer"])
            gen.set_state(st["rng"])
            step, elapsed0 = int(st["step"]), float(st["elapsed"])
        except (OSError, RuntimeError, KeyError, ValueError) as e:
            raise SwmctlError(f"cannot resume from {last_dir}: {str(e).splitlines()[0]}") from None
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "config.yaml") as tmp:
        tmp.write_text(yaml.safe_dump({"data": dirs, **cfg.to_dict()}, sort_keys=False))
    info = {"data": ", ".join(dirs), "training episodes": len(train_keys), "held-out episodes": len(val_keys),
            "training pairs": len(train_data)}
    budget = cfg.max_minutes * 60
    t_start = time.perf_counter()
    losses: list[float] = []
    record: dict[str, Any] = {}
    saved_step = step0 = step  # step0: where this process started (a resumed run's rate counts its own steps)

    def evaluate(elapsed: float) -> None:
        nonlocal saved_step
        record.update({"step": step, "elapsed_s": elapsed, **held_out(model, val_data, cfg)})
        if losses:
            record["loss"] = float(np.mean(losses))
        losses.clear()

        def resume_state(tmp: Path) -> None:
            torch.save({"optimizer": opt.state_dict(), "step": step, "elapsed": elapsed, "rng": gen.get_state()},
                       tmp / STATE)
            write_json_atomic(tmp / SPLIT, {"train": _keys_json(train_keys), "val": _keys_json(val_keys)})

        model.info = info
        model.save(last_dir, card={"steps": step, "held-out PSNR (dB)": f"{record['val_psnr']:.2f}"},
                   extra=resume_state)
        saved_step = step
        with open(out / LOG, "a") as f:
            f.write(json.dumps(record) + "\n")

    interrupted = False
    with _stop_requests() as stop_requested, _ProgressBar(progress, budget, cfg.max_steps, "train AVD") as bar:
        while step < cfg.max_steps and elapsed0 + (time.perf_counter() - t_start) < budget:
            if stop_requested():
                interrupted = True
                break
            model.network.train()
            for group in opt.param_groups:
                group["lr"] = cfg.lr * lr_factor(cfg, step, elapsed0 + time.perf_counter() - t_start)  # type: ignore[arg-type]
            idx = torch.randint(0, len(train_data), (cfg.batch_size,), generator=gen).numpy()
            loss = model.loss(*batch(model, train_data, idx), gen)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip:
                torch.nn.utils.clip_grad_norm_(model.network.parameters(), cfg.grad_clip)
            opt.step()
            step += 1
            losses.append(loss.item())
            elapsed = elapsed0 + time.perf_counter() - t_start
            rec = {"step": step, "loss": losses[-1], "elapsed_s": elapsed,
                   "samples_per_s": (step - step0) * cfg.batch_size / max(time.perf_counter() - t_start, 1e-9)}
            if step % cfg.eval_every == 0 or step >= cfg.max_steps or elapsed >= budget:
                evaluate(elapsed)
                rec.update({"val_loss": record["val_loss"], "best_val_loss": None})
            if on_log is not None:
                on_log(rec)
            bar.update(rec)
        if step != saved_step:
            evaluate(elapsed0 + time.perf_counter() - t_start)
    return {"out": str(out), "world": world, "step": step, "elapsed_s": elapsed0 + time.perf_counter() - t_start,
            "pairs": len(train_data), "last_record": dict(record), "parameters": model.num_parameters(),
            "interrupted": interrupted, "last": str(last_dir)}
