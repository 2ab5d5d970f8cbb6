"""``swmctl train``: one typed request, dispatched to the trainer of its kind.

The four trainers (the world model, the base diffusion policy, the IDQL and AVD baselines) share
the run-folder conventions (resumable ``--out``, a YAML ``--config`` the budget options
override); each keeps its own library call, which this module only routes to.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from swmctl.errors import SwmctlError

KINDS = ("swm", "policy", "idql", "avd")


@dataclass(frozen=True)
class TrainRequest:
    """What ``swmctl train`` was asked, as given (None: the trainer's default)."""

    kind: str = "swm"  # swm | policy | idql | avd
    saqa: Path | None = None  # the world model's SAQA dataset
    data: Sequence[Path] | None = None  # collection folders (policy, idql, avd)
    task: str | None = None  # policy, idql
    out: Path | None = None
    config: Path | None = None
    max_minutes: float | None = None
    max_steps: int | None = None
    seed: int | None = None
    base_model: Path | None = None  # swm: a local Hugging Face checkpoint
    lora: bool = False  # swm with base_model
    init_from: Path | None = None  # swm: a trained world model; policy: a trained base policy
    eval_only: bool = False  # swm: evaluate ``model`` on ``saqa`` instead of training
    model: Path | None = None  # with eval_only
    json_out: bool = False  # with eval_only
    progress: bool = True


def run_training(req: TrainRequest) -> Any:
    """Check the kind and run its trainer (or, with ``eval_only``, the world model's evaluation);
    returns the trainer's summary where it gives one."""
    if req.kind not in KINDS:
        raise SwmctlError(f"--kind must be swm, policy, idql or avd, got {req.kind!r}")
    budget = {"max_minutes": req.max_minutes, "max_steps": req.max_steps, "seed": req.seed}
    if req.init_from is not None and req.kind not in ("swm", "policy"):
        raise SwmctlError(f"--init-from applies to --kind swm (a world model) and policy (a base policy), not {req.kind}")
    if req.kind == "idql":
        from swmctl.policies.commands import run_train_idql

        return run_train_idql(req.data, req.task, req.out, req.config, **budget, progress=req.progress)
    if req.kind == "avd":
        from swmctl.avd.commands import run_train_avd

        return run_train_avd(req.data, req.out, req.config, **budget, progress=req.progress)
    if req.kind == "policy":
        from swmctl.policies.commands import run_train_policy

        return run_train_policy(req.data, req.task, req.out, req.config, **budget, progress=req.progress,
                                resume=True, init_from=req.init_from)
    from swmctl.model import commands

    if req.eval_only:
        return commands.run_eval_only(req.model, req.saqa, req.json_out)
    return commands.run_train(req.saqa, req.out, req.config, req.base_model, req.lora, req.max_minutes,
                              req.max_steps, req.seed, req.init_from)
