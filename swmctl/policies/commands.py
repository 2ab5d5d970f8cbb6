"""Bodies of ``swmctl train --kind policy | idql``: validation, the training run, a one-line summary."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Sequence

from rich.console import Console

from swmctl.errors import SwmctlError


def check_train_args(kind: str, data: Sequence[str | os.PathLike] | str | os.PathLike | None, task: str | None,
                     out: str | os.PathLike | None, needs_task: bool = True) -> list[str | os.PathLike]:
    """The collection folders of ``swmctl train --kind KIND``, after one-line checks of the arguments."""
    if data is None or (not isinstance(data, (str, os.PathLike)) and len(data) == 0):
        raise SwmctlError(f"swmctl train --kind {kind} needs --data DATA_DIR (a folder made by 'swmctl collect')")
    if needs_task and not task:
        raise SwmctlError(f"swmctl train --kind {kind} needs --task TASK (e.g. push_red_moon_to_blue_cube)")
    if out is None:
        raise SwmctlError(f"swmctl train --kind {kind} needs --out RUN_DIR")
    dirs = [data] if isinstance(data, (str, os.PathLike)) else list(data)
    for d in dirs:
        if not Path(d).is_dir():
            raise SwmctlError(f"no such collection folder: {d}")
    return dirs


@contextmanager
def locked_train_run(kind: str, run_kind: str, config_type: Any,
                     data: Sequence[str | os.PathLike] | str | os.PathLike | None, task: str | None,
                     out: str | os.PathLike | None, config: str | os.PathLike | None, max_minutes: float | None,
                     max_steps: int | None, seed: int | None, needs_task: bool = True,
                     overrides: dict[str, Any] | None = None) -> Iterator[tuple[list, Any]]:
    """What every ``swmctl train --kind KIND`` (policy, idql, avd) does before training: one-line
    checks of the arguments and budget, the run's config (``config_type.from_yaml`` of the YAML with
    the command-line overrides, then ``overrides``' non-None values), a check that ``out`` holds no other kind of output (``run_kind``),
    and the run folder locked for the trainer (a second trainer in it would interleave checkpoints).
    Yields (collection folders, config)."""
    from swmctl.model.commands import check_budget_options
    from swmctl.utils.lock import FolderLock
    from swmctl.utils.outdirs import check_out_folder

    dirs = check_train_args(kind, data, task, out, needs_task=needs_task)
    check_budget_options(max_minutes, max_steps, seed)
    cfg = config_type.from_yaml(config, {"max_minutes": max_minutes, "max_steps": max_steps, "seed": seed,
                                         **(overrides or {})})
    check_out_folder(out, run_kind)
    with FolderLock(out):  # type: ignore[arg-type]
        yield dirs, cfg


def run_train_policy(data: Sequence[str | os.PathLike] | str | os.PathLike | None, task: str | None,
                     out: str | os.PathLike | None, config: str | os.PathLike | None = None,
                     max_minutes: float | None = None, max_steps: int | None = None, seed: int | None = None,
                     progress: bool = True, resume: bool = True,
                     init_from: str | os.PathLike | None = None) -> dict[str, Any]:
    """Train (or resume) the base diffusion policy of ``task`` on the collection folder(s) ``data``
    into the run folder ``out``; ``config`` is a YAML file of :class:`PolicyTrainConfig` options,
    and the other options override it when not None (``init_from``: a trained base policy to
    start from, the config's ``init_from``). Prints one summary line; returns the
    summary dict of :func:`swmctl.policies.train.train_policy`."""
    from swmctl.policies.config import PolicyTrainConfig
    from swmctl.policies.train import train_policy

    # a wrong init_from (flag or YAML) fails in train_policy before any episode is loaded, and the
    # run folder's lock removes the folder it created
    with locked_train_run("policy", "policy run", PolicyTrainConfig, data, task, out, config, max_minutes,
                          max_steps, seed, overrides={"init_from": None if init_from is None else str(init_from)}) \
            as (dirs, cfg):
        summary = train_policy(dirs, task, out, cfg, progress=progress, resume=resume)
    best = summary["best_val_loss"]
    state = "stopped (resume by re-running)" if summary["interrupted"] else "trained"
    Console().print(f"{state} to step {summary['step']} in {summary['elapsed_s']:.0f} s "
                    f"({summary['samples_per_s']:.0f} samples/s, {summary['episodes']} episodes); "
                    f"held-out loss {'n/a' if best is None else f'{best:.4f}'}; checkpoints in {out}/best and {out}/last")
    return summary


def run_train_idql(data: Sequence[str | os.PathLike] | None, task: str | None, out: str | os.PathLike | None,
                   config: str | os.PathLike | None = None, max_minutes: float | None = None,
                   max_steps: int | None = None, seed: int | None = None, progress: bool = True) -> dict[str, Any]:
    """Train (or resume) the IDQL baseline of ``task`` on every episode of ``data``; one summary line."""
    from swmctl.policies.idql_train import IDQLTrainConfig, train_idql

    with locked_train_run("idql", "IDQL run", IDQLTrainConfig, data, task, out, config, max_minutes,
                          max_steps, seed) as (dirs, cfg):
        s = train_idql(dirs, str(task), out, cfg, progress=progress)
    r = s["last_record"]

    def fmt(k: str) -> str:
        return "n/a" if r.get(k) is None else f"{r[k]:.4f}"

    state = "stopped (resume by re-running)" if s["interrupted"] else "trained"
    Console().print(f"{state} IDQL to step {s['step']} in {s['elapsed_s']:.0f} s on {s['transitions']} transitions "
                    f"({s['successes']} reach success); held-out BC {fmt('val_bc_loss')}, V {fmt('val_v_loss')}, "
                    f"Q {fmt('val_q_loss')}; agent in {s['last']}", highlight=False)
    return s
