"""Training the world model on a SAQA dataset, through Hugging Face accelerate.

``accelerate launch -m swmctl train ...`` (GPUs) or ``torchrun --nproc_per_node N -m swmctl train ...``
(CPU processes, gloo) runs the same loop on several processes: each
process draws its own batches (seed + process index), gradients are averaged by accelerate, and
only the main process evaluates and writes checkpoints. A run folder holds ``last/`` and
``best/`` checkpoints, ``trainer_state.pt`` (optimizer, step, elapsed time; plain tensors loaded
with ``weights_only=True``), ``config.yaml`` (the resolved config) and ``log.jsonl``; re-running
the same command resumes from ``last/``.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import yaml

from swmctl.data.saqa import SaqaDataset
from swmctl.errors import SwmctlError
from swmctl.model.actions import ActionStats
from swmctl.model.batching import GroupedBatcher
from swmctl.model.checkpoint import resolve_checkpoint
from swmctl.model.colour_prior import rotate_hues
from swmctl.model.metrics import QAReport, RankReport, evaluate, evaluate_ranking
from swmctl.model.paligemma import check_base_model
from swmctl.model.swm import SemanticWorldModel
from swmctl.data.saqa.checks import check_test_split
from swmctl.model.run_state import CheckpointClock, load_run_state, restore_optimizer
from swmctl.utils.io import atomic_path, read_yaml_mapping
from swmctl.utils.schema import load_dataclass, with_context

# Per-world facts the model needs: the camera frame size and the action bounds.
WORLD_IO = {
    "langtable": {"source_image_size": (180, 320), "image_size": (90, 160), "low": -0.03, "high": 0.03, "dim": 2},
    "ogbench": {"source_image_size": (224, 224), "image_size": (112, 112), "low": -1.0, "high": 1.0, "dim": 5},
}


@dataclass
class TrainConfig:
    max_steps: int = 100_000
    max_minutes: float = 60.0  # wall-clock budget; whichever of steps / minutes comes first
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup_steps: int = 200
    images_per_batch: int = 16
    questions_per_image: int = 16
    aux_weight: float = 1.0  # attention position supervision (training-time aid)
    rank_weight: float = 1.0  # pairwise ranking loss between branches of one start and question
    # The same among branches with one answer, ordered by how far their outcome lies towards "yes"
    # (closer / touching / moved / on-top families; swmctl.model.swm.graded_rank_loss), and the
    # smallest difference of that outcome that makes a pair, in the world's graded unit
    # (World.graded_points): LangTable half image heights (1 cm ~ 0.04), OGBench metres (0.005 = 5 mm).
    graded_rank_weight: float = 0.0
    graded_rank_margin: float = 0.02
    # Squared error of every object's position after each action (needs model: {path_head: true}).
    path_weight: float = 0.0
    branch_group_prob: float = 0.5  # share of a batch's frames drawn as whole branch question groups
    rank_eval_groups: int = 1000  # held-out branch question groups for the AUC logged at each eval
    # Share of training frames whose hues (and their questions' hue tokens) are turned together
    # (swmctl.model.colour_prior.rotate_hues); needs model: {colour_prior: true}.
    hue_augment: float = 0.0
    grad_clip: float = 1.0
    eval_every: int = 500
    eval_rows: int = 4096
    seed: int = 0
    model: dict[str, Any] = field(default_factory=dict)  # EmbeddedSWMConfig overrides
    checkpoint_minutes: float = 5.0  # last/ + trainer_state.pt by time too (swmctl.model.run_state)
    first_checkpoint_minutes: float = 0.5  # the first one early, so a kill in the first minutes loses little
    threads: int = 0  # torch CPU threads; 0: chosen by swmctl.utils.threads (1 when the CPU is shared)
    # Fine-tune: start from this trained world model's weights and tokenizer (a run folder's best/,
    # or a checkpoint folder) with a fresh optimiser and schedule, instead of from scratch.
    init_from: str | None = None

    @classmethod
    def from_yaml(cls, path: str | os.PathLike | None, overrides: dict[str, Any] | None = None) -> "TrainConfig":
        data: dict[str, Any] = read_yaml_mapping(path) if path is not None else {}
        data.update({k: v for k, v in (overrides or {}).items() if v is not None})
        where = f"train config {path}" if path is not None else "train options"
        cfg = load_dataclass(cls, data, where)
        with_context(cfg.check, where)
        return cfg

    def check(self) -> None:
        for name in ("max_steps", "images_per_batch", "questions_per_image", "eval_every", "eval_rows"):
            if int(getattr(self, name)) < 1:
                raise SwmctlError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise SwmctlError(f"lr must be a positive number, got {self.lr}")
        if not 0.0 <= float(self.hue_augment) <= 1.0:
            raise SwmctlError(f"hue_augment must be a probability in [0, 1], got {self.hue_augment}")
        if self.max_minutes <= 0:
            raise SwmctlError(f"max_minutes must be > 0, got {self.max_minutes}")
        if self.init_from is not None and self.model:
            raise SwmctlError("init_from: the architecture is the checkpoint's; drop the model: options")
        check_train_numbers(self)


def lr_factor(cfg: TrainConfig, step: int, elapsed_s: float) -> float:
    """Linear warm-up, then cosine decay to 10% over the budget: whichever of the step and the
    wall-clock budgets is closer to running out sets the progress, so a time-limited run anneals."""
    if step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    t = min(1.0, max(step / cfg.max_steps, elapsed_s / (cfg.max_minutes * 60)))
    return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * t))


def _world_of(ds: SaqaDataset) -> str:
    worlds = {c["env"] for c in ds.meta["collections"]}
    if len(worlds) != 1:
        raise SwmctlError(f"{ds.root} mixes worlds {sorted(worlds)}; train one model per world")
    return worlds.pop()


def _all_questions(path: Path) -> list[str]:
    ds = SaqaDataset(path, "all")
    col = ds.table["question"].combine_chunks()
    return [str(q) for q in (col.dictionary.to_pylist() if hasattr(col, "dictionary") else set(col.to_pylist()))]


def train(saqa_dir: str | os.PathLike, out_dir: str | os.PathLike, cfg: TrainConfig,
          on_log: Callable[[dict[str, Any]], None] | None = None, base_model: str | os.PathLike | None = None,
          lora: bool = False, should_stop: Callable[[], bool] | None = None) -> dict[str, Any]:
    """Train (or resume) a world model; returns the final log record (``budget_spent``: a resumed
    run had nothing left to do). ``should_stop()`` true ends the run early with a checkpoint.

    ``base_model``: a local PaliGemma checkpoint folder to fine-tune (fully, or with LoRA adapters
    if ``lora``) instead of the embedded model; ``cfg.model`` then holds
    ``swmctl.model.paligemma.OPTIONS`` overrides. Resuming needs the same backbone options.
    """
    from accelerate import Accelerator

    check_backbone(base_model, lora)  # one-line errors before any data is read
    if cfg.init_from is not None and base_model is not None:
        raise SwmctlError("init_from and --base-model both choose the starting weights; give one")

    saqa_dir, out = Path(saqa_dir), Path(out_dir)
    acc = Accelerator(cpu=not torch.cuda.is_available())
    train_ds = SaqaDataset(saqa_dir, "train")
    test_ds = SaqaDataset(saqa_dir, "test")
    check_test_split(saqa_dir, len(test_ds))  # training measures itself there: fail before training
    world = _world_of(train_ds)
    io = WORLD_IO[world]
    stats = ActionStats.from_bounds(io["low"], io["high"], dim=io["dim"])
    torch.manual_seed(cfg.seed)
    state_path = out / "trainer_state.pt"
    resume = (out / "last").is_dir() and state_path.is_file()
    if resume:
        model = SemanticWorldModel.load(out / "last")
        _check_resume(model, out, base_model, lora)
        model.network.train()
    elif cfg.init_from is not None:
        model = init_model(cfg.init_from, world, stats, _all_questions(saqa_dir))
        model.network.train()
    elif base_model is not None:
        model = SemanticWorldModel.build([], stats, world, io["source_image_size"], base_model=base_model, lora=lora,
                                         **{"max_actions": 32, **cfg.model})  # image size: the checkpoint's
        model.network.train()
    else:
        model_cfg = {"image_size": io["image_size"], "max_actions": 32, "action_path": True, **cfg.model}
        model = SemanticWorldModel.build(_all_questions(saqa_dir), stats, world, io["source_image_size"], **model_cfg)
    out.mkdir(parents=True, exist_ok=True)
    if acc.is_main_process:
        with atomic_path(out / "config.yaml") as tmp:
            run = {"saqa": str(saqa_dir), "base_model": None if base_model is None else str(base_model), "lora": lora}
            tmp.write_text(yaml.safe_dump({**run, **asdict(cfg)}, sort_keys=False))
    # only what is trainable: under LoRA the frozen base has no optimiser state (and the same
    # filter after a reload gives the same parameter order, so a resumed optimiser state fits)
    params = [p for p in model.network.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    step, best, elapsed0 = 0, -1.0, 0.0
    if resume:
        st = load_run_state(state_path)
        restore_optimizer(opt, st, state_path)
        step, best, elapsed0 = int(st["step"]), float(st["best"]), float(st["elapsed"])
        trained_on = st.get("saqa")  # absent in states written before it was recorded
        if trained_on is not None and trained_on != _data_id(saqa_dir):
            # continuing on another dataset: the old best was measured on another test split and
            # would keep best/ frozen at the old model
            best = -1.0
    network, opt = acc.prepare(model.network, opt)
    batcher = GroupedBatcher(train_ds, model.tokenizer, stats, tuple(model.config.image_size), model.config.max_actions,
                             n_roles=model.config.n_roles, images=cfg.images_per_batch,
                             questions_per_image=cfg.questions_per_image,
                             seed=cfg.seed * 1000 + acc.process_index + step,
                             max_question_len=model.config.max_question_len,
                             branch_group_prob=cfg.branch_group_prob)
    if resume and (step >= cfg.max_steps or elapsed0 >= cfg.max_minutes * 60):
        return {"step": step, "elapsed_s": elapsed0, "budget_spent": True}
    hue_ids = None
    if cfg.hue_augment:
        if not getattr(model.config, "colour_prior", False):
            raise SwmctlError("hue_augment needs the colour prior (model: {colour_prior: true})")
        hue_ids = torch.tensor(model.config.hue_token_ids)
    if cfg.path_weight and not getattr(model.config, "path_head", False):
        raise SwmctlError("path_weight needs the per-step position head (model: {path_head: true})")
    hue_rng = np.random.default_rng(cfg.seed * 7919 + step)
    clock = CheckpointClock(elapsed0, cfg.first_checkpoint_minutes * 60, cfg.checkpoint_minutes * 60)
    stopping = should_stop or (lambda: False)
    t0 = time.perf_counter()
    seen = 0
    record: dict[str, Any] = {}
    while step < cfg.max_steps and elapsed0 + (time.perf_counter() - t0) < cfg.max_minutes * 60 and not stopping():
        batch = batcher.next().to(acc.device)
        if hue_ids is not None:
            pixels, ids = rotate_hues(batch.pixel_values, batch.input_ids, batch.image_index, hue_ids,
                                      cfg.hue_augment, hue_rng, model.config.colour_bins)
            batch = replace(batch, pixel_values=pixels, input_ids=ids)
        lr = cfg.lr * lr_factor(cfg, step, elapsed0 + time.perf_counter() - t0)
        for group in opt.param_groups:
            group["lr"] = lr
        with acc.autocast():
            loss, m = model.loss(batch, cfg.aux_weight, network=network, rank_weight=cfg.rank_weight,
                                 path_weight=cfg.path_weight, graded_rank_weight=cfg.graded_rank_weight,
                                 graded_rank_margin=cfg.graded_rank_margin)
        acc.backward(loss)
        if cfg.grad_clip:
            acc.clip_grad_norm_(network.parameters(), cfg.grad_clip)
        opt.step()
        opt.zero_grad()
        step += 1
        seen += len(batch.labels)
        elapsed = elapsed0 + time.perf_counter() - t0
        last = step >= cfg.max_steps or elapsed >= cfg.max_minutes * 60 or stopping()
        record = {"step": step, "loss": loss.item(), **m, "samples_per_s": seen * acc.num_processes / (time.perf_counter() - t0),
                  "lr": lr, "elapsed_s": elapsed, "processes": acc.num_processes}
        if step % cfg.eval_every == 0 or last:
            if acc.is_main_process:
                model.network = acc.unwrap_model(network)
                rep = evaluate(model, test_ds, max_rows=cfg.eval_rows, seed=cfg.seed)
                model.network.train()
                record["test"] = {"accuracy": rep.accuracy, "balanced_accuracy": rep.balanced_accuracy, "ece": rep.ece}
                rank = evaluate_ranking(model, test_ds, max_groups=cfg.rank_eval_groups, seed=cfg.seed, shuffle=False)
                if rank is not None:
                    record["test"]["auc"] = {"mean": rank.mean_auc, "fine": rank.mean_auc_fine, **rank.auc}
                model.network.train()
                card = {"data": str(saqa_dir), "steps": step, "test accuracy": f"{rep.accuracy:.4f}",
                        "test balanced accuracy": f"{rep.balanced_accuracy:.4f}"}
                if cfg.init_from is not None:
                    card["fine-tuned from"] = str(cfg.init_from)
                score = selection_score(rep.balanced_accuracy, None if rank is None else rank.mean_auc)
                if rank is not None:
                    card["test ranking AUC"] = f"{rank.mean_auc:.4f}"
                if score > best:
                    best = score
                    model.save(out / "best", card)
                model.save(out / "last", card)
                _save_state(state_path, opt, step, best, elapsed, saqa_dir)
                with open(out / "log.jsonl", "a") as f:
                    f.write(json.dumps(record) + "\n")
            acc.wait_for_everyone()
        elif acc.is_main_process and clock.due(elapsed):  # a checkpoint by time (no evaluation)
            model.network = acc.unwrap_model(network)
            model.save(out / "last", {"data": str(saqa_dir), "steps": step, "saved": "by time"})
            _save_state(state_path, opt, step, best, elapsed, saqa_dir)
        if on_log is not None and acc.is_main_process:
            on_log(record)
    return record


def init_model(init_from: str | os.PathLike, world: str, stats: ActionStats, questions: list[str]) -> SemanticWorldModel:
    """The trained world model a fine-tune starts from, checked against the data it will see:
    the same world, action bounds, and a vocabulary that has every word of the questions (an
    unknown word would silently become [UNK])."""
    model = SemanticWorldModel.load(resolve_checkpoint(Path(init_from)))
    if model.world != world:
        raise SwmctlError(f"init_from {init_from} is a {model.world} model, the data is {world}")
    if model.action_stats.dim != stats.dim or not (np.allclose(model.action_stats.low, stats.low)
                                                   and np.allclose(model.action_stats.high, stats.high)):
        raise SwmctlError(f"init_from {init_from} normalises actions from other bounds than the {world} data's")
    unk = model.tokenizer.unk_token_id
    if unk is not None:
        ids = model.tokenizer(questions)["input_ids"]
        for q, row in zip(questions, ids):
            if unk in row:
                raise SwmctlError(f"init_from {init_from}: its vocabulary lacks a word of the question {q!r}; "
                                  "train from scratch on this data")
    return model


def selection_score(balanced_accuracy: float, ranking_auc: float | None) -> float:
    """What best/ keeps the maximum of: held-out balanced accuracy, averaged with the within-start
    ranking AUC when the test split has branch groups (accuracy alone keeps a model that answers
    from the image and stops improving at ranking, which is what planning needs)."""
    if ranking_auc is None or not math.isfinite(ranking_auc):
        return float(balanced_accuracy)
    return 0.5 * (float(balanced_accuracy) + float(ranking_auc))


def check_backbone(base_model: str | os.PathLike | None, lora: bool) -> None:
    """Validate the backbone options: LoRA needs a base model, which must be a local PaliGemma folder."""
    if lora and base_model is None:
        raise SwmctlError("--lora needs --base-model PATH (LoRA adapts a PaliGemma checkpoint)")
    if base_model is not None:
        check_base_model(base_model)


def _check_resume(model: SemanticWorldModel, out: Path, base_model: str | os.PathLike | None, lora: bool) -> None:
    """Resuming continues the run's own backbone: asking for another one is an error, not a restart."""
    was = "the embedded model" if model.backbone == "embedded" else \
        f"PaliGemma ({'LoRA' if model.network.lora else 'full fine-tuning'})"
    asked = "the embedded model" if base_model is None else f"PaliGemma ({'LoRA' if lora else 'full fine-tuning'})"
    if was != asked:
        raise SwmctlError(f"{out} is a run of {was}, this command asks for {asked}; "
                          "re-run with the run's own --base-model/--lora options or use a new --out")


def _data_id(saqa_dir: Path) -> str:
    return os.path.realpath(saqa_dir)


def _save_state(path: Path, opt, step: int, best: float, elapsed: float, saqa_dir: Path) -> None:
    with atomic_path(path) as tmp:
        torch.save({"optimizer": opt.state_dict(), "step": step, "best": best, "elapsed": elapsed,
                    "saqa": _data_id(saqa_dir)}, tmp)


def eval_only(model_dir: str | os.PathLike, saqa_dir: str | os.PathLike, max_rows: int = 20000,
              max_groups: int = 4000) -> dict[str, QAReport | RankReport]:
    """Future-QA accuracy of a trained model on the test split and, where present, the OOD test
    split; on datasets with branch rows also the within-start ranking (``test ranking`` ...)."""
    model = SemanticWorldModel.load(model_dir)
    out: dict[str, QAReport | RankReport] = {}
    for split in ("test", "ood"):
        ds = SaqaDataset(saqa_dir, split)
        if len(ds):
            out[split] = evaluate(model, ds, max_rows=max_rows)
            rank = evaluate_ranking(model, ds, max_groups=max_groups)
            if rank is not None:
                out[f"{split} ranking"] = rank
    if not out:
        raise SwmctlError(f"{saqa_dir} has no test rows")
    return out


def check_train_numbers(cfg: TrainConfig) -> None:
    """Ranges of the options the typed loading cannot express (counts >= 0, finite budgets)."""
    from swmctl.utils import validate

    validate.positive("max_minutes", cfg.max_minutes)
    validate.seed("seed", cfg.seed)
    for name in ("warmup_steps", "threads"):
        validate.count(name, getattr(cfg, name), minimum=0)
    for name in ("weight_decay", "aux_weight", "path_weight", "grad_clip", "rank_weight", "graded_rank_weight",
                 "graded_rank_margin"):
        validate.number(name, getattr(cfg, name), lo=0)
    validate.positive("checkpoint_minutes", cfg.checkpoint_minutes)
    validate.positive("first_checkpoint_minutes", cfg.first_checkpoint_minutes)
