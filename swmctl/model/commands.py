"""Bodies of ``swmctl train`` (world model) and ``swmctl ask``: validation, progress, printing."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from swmctl.errors import SwmctlError


def resolve_checkpoint(path: Path | None) -> Path:
    """A run folder (its ``best/`` checkpoint) or a checkpoint folder itself."""
    if path is None:
        raise SwmctlError("--model RUN_DIR is required (a folder made by 'swmctl train')")
    p = Path(path)
    if not p.exists():
        raise SwmctlError(f"no such model folder: {p}")
    for cand in (p / "best", p / "last", p):
        if (cand / "model.safetensors").is_file():
            return cand
    raise SwmctlError(f"{p} holds no world-model checkpoint (model.safetensors)")


def run_train(saqa: Path | None, out: Path | None, config: Path | None, base_model: Path | str | None, lora: bool,
              max_minutes: float | None, max_steps: int | None, seed: int | None) -> None:
    """``swmctl train`` of the world model: the embedded one, or with ``base_model`` a local
    PaliGemma checkpoint fine-tuned in full or, with ``lora``, through LoRA adapters."""
    from swmctl.model.train import TrainConfig, check_backbone, train

    if saqa is None or out is None:
        raise SwmctlError("swmctl train needs --saqa SAQA_DIR and --out RUN_DIR")
    check_backbone(base_model, lora)  # before the progress bar starts
    cfg = TrainConfig.from_yaml(config, {"max_minutes": max_minutes, "max_steps": max_steps, "seed": seed})
    from swmctl.data.saqa.dataset import read_meta

    read_meta(saqa)  # a bad --saqa fails before the progress bar starts
    console = Console(stderr=True)
    progress = Progress(TextColumn("[bold]train"), BarColumn(), TextColumn("{task.fields[info]}"), TimeElapsedColumn(),
                        TextColumn("ETA"), TimeRemainingColumn(), console=console)
    budget = cfg.max_minutes * 60
    with progress:
        task = progress.add_task("train", total=budget, info="")

        def on_log(r: dict[str, Any]) -> None:
            info = f"step {r['step']} loss {r['loss']:.3f} acc {r['acc']:.3f} {r['samples_per_s']:.0f} samples/s"
            if "test" in r:
                info += f" | test {r['test']['accuracy']:.3f} (balanced {r['test']['balanced_accuracy']:.3f})"
            frac = max(r["elapsed_s"] / budget, r["step"] / cfg.max_steps)
            progress.update(task, completed=frac * budget, info=info)

        last = train(saqa, out, cfg, on_log=on_log, base_model=base_model, lora=lora)
    Console().print(f"trained to step {last.get('step')} in {last.get('elapsed_s', 0):.0f} s; "
                    f"checkpoints in {out}/best and {out}/last")


def run_eval_only(model: Path | None, saqa: Path | None, json_out: bool) -> None:
    from swmctl.model.train import eval_only

    if saqa is None:
        raise SwmctlError("--eval-only needs --saqa SAQA_DIR")
    reports = eval_only(resolve_checkpoint(model), saqa)
    if json_out:
        print(json.dumps({k: v.to_dict() for k, v in reports.items()}, indent=2))
        return
    from swmctl.model.metrics import RankReport

    console = Console()
    for split, rep in reports.items():
        if isinstance(rep, RankReport):
            _print_ranking(console, split, rep)
            continue
        t = Table(title=f"{split}: {rep.n} questions, accuracy {rep.accuracy:.3f}, balanced {rep.balanced_accuracy:.3f}, "
                  f"ECE {rep.ece:.3f}, yes-rate {rep.yes_rate:.2f}", title_justify="left")
        t.add_column("family")
        t.add_column("accuracy", justify="right")
        t.add_column("balanced", justify="right")
        for f in rep.per_family:
            t.add_row(f, f"{rep.per_family[f]:.3f}", f"{rep.per_family_balanced[f]:.3f}")
        console.print(t)
        console.print("per horizon: " + ", ".join(f"{k} {v:.3f}" for k, v in rep.per_bucket.items()))


def _print_ranking(console: Console, split: str, rep: Any) -> None:
    """The within-start ranking table of :func:`swmctl.model.metrics.evaluate_ranking`."""
    t = Table(title=f"{split}: {rep.groups} branch question groups, {rep.rows} rows; within-start AUC "
              f"{rep.mean_auc:.3f} (fine spread {rep.mean_auc_fine:.3f}); branch accuracy "
              f"{rep.accuracy.get('all', float('nan')):.3f}, shuffled actions "
              f"{rep.shuffled_accuracy.get('all', float('nan')):.3f}", title_justify="left")
    for c in ("family", "AUC", "pairs", "AUC fine", "AUC policy", "accuracy", "shuffled", "drop"):
        t.add_column(c, justify="left" if c == "family" else "right")

    def fmt(d: dict, f: str) -> str:
        return f"{d[f]:.3f}" if f in d else "-"

    for f in sorted(k for k in rep.accuracy if k != "all"):
        drop = rep.accuracy[f] - rep.shuffled_accuracy[f] if f in rep.shuffled_accuracy else float("nan")
        t.add_row(f, fmt(rep.auc, f), str(rep.pairs.get(f, 0)), fmt(rep.auc_fine, f), fmt(rep.auc_policy, f),
                  fmt(rep.accuracy, f), fmt(rep.shuffled_accuracy, f), f"{drop:+.3f}")
    Console(width=max(console.width, 130)).print(t)  # wider than 80 columns: do not truncate names


def load_image(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except FileNotFoundError:
        raise SwmctlError(f"no such image: {path}") from None
    except (UnidentifiedImageError, OSError) as e:
        raise SwmctlError(f"cannot read image {path}: {e}") from None


def load_actions(path: Path | None) -> np.ndarray | None:
    if path is None:
        return None
    try:
        a = np.load(path, allow_pickle=False)  # never unpickle
    except FileNotFoundError:
        raise SwmctlError(f"no such actions file: {path}") from None
    except (ValueError, OSError) as e:
        raise SwmctlError(f"cannot read actions {path} (a .npy array of shape (T, action_dim)): {e}") from None
    if a.dtype.kind not in "fiu":
        raise SwmctlError(f"actions in {path} must be numbers, got dtype {a.dtype}")
    return a.astype(np.float32)


def run_ask(image: Path | None, questions: Sequence[str] | None, actions: Path | None, model: Path | None,
            json_out: bool, attention: Path | None = None) -> None:
    from swmctl.model.swm import SemanticWorldModel

    if image is None or not questions:
        raise SwmctlError("usage: swmctl ask IMAGE QUESTION [QUESTION ...] [--actions a.npy] --model RUN_DIR")
    img = load_image(image)  # cheap checks before loading the model
    acts = load_actions(actions)
    m = SemanticWorldModel.load(resolve_checkpoint(model))
    if attention is not None and m.backbone != "embedded":  # before any answer is printed
        raise SwmctlError("attention maps are only available for the embedded model")
    p = m.prob_yes(img, acts, list(questions))
    rows = [{"question": q, "answer": "yes" if py >= 0.5 else "no", "p_yes": float(py)} for q, py in zip(questions, p)]
    if attention is not None:
        from swmctl.model.attention import attention_maps
        from swmctl.report.attention import save_attention

        save_attention(attention, img, attention_maps(m, img, acts, list(questions)))
    if json_out:
        extra = {} if attention is None else {"attention": str(attention)}
        print(json.dumps({"image": str(image), "actions": 0 if acts is None else int(len(acts)), "answers": rows,
                          **extra}))
        return
    for r in rows:
        print(f"{r['answer']:3s}  p(yes)={r['p_yes']:.3f}  {r['question']}")
    if attention is not None:
        print(f"attention maps: {attention}")
