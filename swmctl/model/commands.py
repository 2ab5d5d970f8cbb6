"""Bodies of ``swmctl train`` (world model) and ``swmctl ask``: validation, progress, printing."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from swmctl.data.saqa.checks import check_test_split
from swmctl.errors import SwmctlError
from swmctl.model.checkpoint import check_checkpoint, resolve_checkpoint  # noqa: F401 (re-exported)
from swmctl.utils import validate
from swmctl.utils.lock import FolderLock
from swmctl.utils.outdirs import check_out_folder
from swmctl.utils.schema import check_against_defaults, init_defaults
from swmctl.utils.signals import stop_requests
from swmctl.utils.threads import apply_threads
from swmctl.model.inputs import check_action_bounds, load_actions, load_image  # noqa: F401 (re-exported)


def run_train(saqa: Path | None, out: Path | None, config: Path | None, base_model: Path | str | None, lora: bool,
              max_minutes: float | None, max_steps: int | None, seed: int | None,
              init_from: Path | None = None) -> None:
    """``swmctl train`` of the world model: the embedded one, or with ``base_model`` a local
    PaliGemma checkpoint fine-tuned in full or, with ``lora``, through LoRA adapters; with
    ``init_from`` (or the config's ``init_from``) a trained world model fine-tuned on new data."""
    from swmctl.model.train import TrainConfig, check_backbone, train

    if saqa is None or out is None:
        raise SwmctlError("swmctl train needs --saqa SAQA_DIR and --out RUN_DIR")
    check_budget_options(max_minutes, max_steps, seed)
    check_backbone(base_model, lora)  # before the progress bar starts
    cfg = TrainConfig.from_yaml(config, {"max_minutes": max_minutes, "max_steps": max_steps, "seed": seed,
                                         "init_from": None if init_from is None else str(init_from)})
    check_model_options(cfg.model, base_model, config)
    if cfg.init_from is not None:
        resolve_checkpoint(Path(cfg.init_from))  # a wrong path fails before the progress bar starts
    from swmctl.data.saqa.dataset import read_meta

    meta = read_meta(saqa)  # a bad --saqa fails before the progress bar starts
    check_test_split(saqa, meta["rows_by_split"].get("test", 0))
    check_out_folder(out, "world-model run")
    lock = FolderLock(out).acquire()  # before reading the run's state: another train may be writing it
    try:
        check_resumable(out)
        apply_threads(cfg.threads)
    except BaseException:
        lock.release()
        raise
    console = Console(stderr=True)
    progress = Progress(TextColumn("[bold]train"), BarColumn(), TextColumn("{task.fields[info]}"), TimeElapsedColumn(),
                        TextColumn("ETA"), TimeRemainingColumn(), console=console)
    budget = cfg.max_minutes * 60
    with lock, progress:  # released when training ends
        task = progress.add_task("train", total=budget, info="")

        def on_log(r: dict[str, Any]) -> None:
            info = f"step {r['step']} loss {r['loss']:.3f} acc {r['acc']:.3f} {r['samples_per_s']:.0f} samples/s"
            if "test" in r:
                info += f" | test {r['test']['accuracy']:.3f} (balanced {r['test']['balanced_accuracy']:.3f})"
            frac = max(r["elapsed_s"] / budget, r["step"] / cfg.max_steps)
            progress.update(task, completed=frac * budget, info=info)

        with stop_requests() as stop_requested:
            last = train(saqa, out, cfg, on_log=on_log, base_model=base_model, lora=lora, should_stop=stop_requested)
    if last.get("budget_spent"):
        Console().print(f"{out} is already trained to step {last['step']} ({last['elapsed_s'] / 60:.1f} min): its "
                        f"budget (max_steps {cfg.max_steps}, max_minutes {cfg.max_minutes:g}) is spent; nothing to do. "
                        "Raise --max-steps / --max-minutes to train on.", soft_wrap=True)
        return
    if stop_requested():
        Console().print(f"interrupted at step {last.get('step')}: checkpoint saved in {out}/last; "
                        "re-run the same command to resume")
        raise SystemExit(130)
    Console().print(f"trained to step {last.get('step')} in {last.get('elapsed_s', 0):.0f} s; "
                    f"checkpoints in {out}/best and {out}/last")


def check_resumable(out: Path) -> None:
    """A run folder to resume: its state and last/ checkpoint read cleanly (before anything is written)."""
    from swmctl.model.run_state import load_run_state

    state = Path(out) / "trainer_state.pt"
    if (Path(out) / "last").is_dir() and state.is_file():
        st = load_run_state(state)
        check_checkpoint(Path(out) / "last")
        Console(stderr=True).print(f"resuming {out} from step {st['step']} ({st['elapsed'] / 60:.1f} min trained)",
                                   highlight=False, soft_wrap=True)


def check_budget_options(max_minutes: float | None, max_steps: int | None, seed: int | None) -> None:
    """The budget options of ``swmctl train`` (both kinds): finite, positive, whole where a count."""
    validate.optional(validate.positive, "--max-minutes", max_minutes)
    validate.optional(validate.count, "--max-steps", max_steps)
    validate.optional(validate.seed, "--seed", seed)


def check_model_options(model: Any, base_model: Path | str | None, config: Path | None) -> None:
    """The ``model:`` section of a train config: known keys of the backbone, values of their types."""
    where = f"train config {config}: model" if config is not None else "model options"
    if base_model is not None:
        from swmctl.model.paligemma import OPTIONS

        check_against_defaults(model, OPTIONS, where)
        return
    from swmctl.model.embedded import EmbeddedSWMConfig

    defaults = init_defaults(EmbeddedSWMConfig)
    fixed = ("vocab_size", "action_dim", "pad_token_id", "n_answers")  # set from the data and tokenizer
    check_against_defaults(model, {k: v for k, v in defaults.items() if k not in fixed}, where)
    for k, v in model.items():
        if isinstance(v, int) and not isinstance(v, bool) and v < 1:
            raise SwmctlError(f"{where}: {k} must be >= 1, got {v}")


def run_eval_only(model: Path | None, saqa: Path | None, json_out: bool) -> None:
    from swmctl.model.train import eval_only

    if saqa is None:
        raise SwmctlError("--eval-only needs --saqa SAQA_DIR")
    from swmctl.data.saqa.dataset import read_meta
    from swmctl.model.checkpoint import check_checkpoint

    ckpt = resolve_checkpoint(model)
    world = check_checkpoint(ckpt)["world"]
    other = sorted({c["env"] for c in read_meta(saqa)["collections"]} - {world})
    if other:
        raise SwmctlError(f"{ckpt} is a {world} model and {saqa} holds {', '.join(other)} questions")
    reports = eval_only(ckpt, saqa)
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
        if rep.per_novelty:
            console.print("by what the question names: " + ", ".join(
                f"{k} {v:.3f} ({rep.novelty_rows[k]} rows)" for k, v in rep.per_novelty.items()))


def _print_ranking(console: Console, split: str, rep: Any) -> None:
    """The within-start ranking table of :func:`swmctl.model.metrics.evaluate_ranking`."""
    t = Table(title=f"{split}: {rep.groups} branch question groups, {rep.rows} rows; within-start AUC "
              f"{rep.mean_auc:.3f} (fine spread {rep.mean_auc_fine:.3f}"
              + (f", base-policy samples {rep.mean_auc_policy:.3f}" if rep.auc_policy else "") + "); branch accuracy "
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


def run_ask(image: Path | None, questions: Sequence[str] | None, actions: Path | None, model: Path | None,
            json_out: bool, attention: Path | None = None, world: str | None = None) -> None:
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.pretrained import default_world_model, world_of_image

    if image is None or not questions:
        raise SwmctlError("usage: swmctl ask IMAGE QUESTION [QUESTION ...] [--actions a.npy] [--model RUN_DIR]")
    if world is not None and model is not None:
        raise SwmctlError("--world picks a shipped world model: give --world or --model, not both")
    if world is not None:
        from swmctl.envs import WORLD_MODULES

        if world not in WORLD_MODULES:
            raise SwmctlError(f"--world must be one of {', '.join(sorted(WORLD_MODULES))}, got {world!r}")
    img = load_image(image)  # cheap checks before loading the model
    acts = load_actions(actions)
    if model is None:  # the shipped model of the image's world
        model = default_world_model(world or world_of_image(*img.shape[:2]))
        Console(stderr=True).print(f"using the shipped world model {model}", highlight=False, soft_wrap=True)
    m = SemanticWorldModel.load(resolve_checkpoint(model))
    if attention is not None and m.backbone != "embedded":  # before any answer is printed
        raise SwmctlError("attention maps are only available for the embedded model")
    check_action_bounds(acts, m.action_stats.low, m.action_stats.high, actions)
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
