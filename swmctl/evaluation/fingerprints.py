"""Fingerprints of the weights an evaluation loads.

An evaluation folder resumes by its settings, and its settings name checkpoints by path. A model
retrained into the same folder, or a package whose shipped model was replaced, keeps the path:
without the weights' own fingerprint a resumed evaluation would silently mix episodes of two
models. ``eval_weights.json`` records a sha256 per checkpoint; a resume whose weights differ is an
error. Where every checkpoint has a recorded fingerprint, the fingerprint is its identity and the
path is not: the same run named by a relative or an absolute path, or a copy of it, resumes.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from swmctl.errors import SwmctlError
from swmctl.data.manifest import read_json
from swmctl.utils.io import write_json_atomic

FILE = "eval_weights.json"


def weights_digest(checkpoint: Path) -> str:
    """sha256 over the ``*.safetensors`` files (names and bytes) of a checkpoint folder."""
    h = hashlib.sha256()
    for f in sorted(Path(checkpoint).glob("*.safetensors")):
        h.update(f.name.encode())
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def checkpoint_digests(model: str | None, policies: dict[str, str], avd: str | None) -> dict[str, str]:
    """The weights' digests of an evaluation's world model, base policies (by role) and AVD, each
    of the checkpoint folder its own loader resolves (a run's ``best/`` or ``last/``). A path that
    does not resolve gets none: its loader reports it when the episodes start."""
    from swmctl.avd.model import resolve_avd_checkpoint
    from swmctl.model.checkpoint import resolve_checkpoint
    from swmctl.policies.proposer import resolve_policy_checkpoint

    named = [(role, resolve_policy_checkpoint, path) for role, path in policies.items()]
    named += [("model", resolve_checkpoint, model and Path(model)), ("avd", resolve_avd_checkpoint, avd)]
    out = {}
    for role, resolve, path in named:
        if path:
            try:
                out[role] = weights_digest(resolve(path))
            except SwmctlError:
                continue
    return out


def recorded_digests(folder: Path) -> dict[str, str]:
    """The fingerprints ``folder`` recorded, by role ({} before the fingerprints existed)."""
    path = Path(folder) / FILE
    old = read_json(path, "checkpoint fingerprints") if path.exists() else {}
    if not isinstance(old, dict):
        raise SwmctlError(f"{path}: expected a JSON object of checkpoint fingerprints")
    return old


def check_and_record(folder: Path, digests: dict[str, str]) -> None:
    """Raise if ``folder`` recorded other weights for a role; then record ``digests``. Folders
    written before the fingerprints existed cannot be checked: their record starts now."""
    path = folder / FILE
    old = recorded_digests(folder)
    changed = sorted(k for k, v in digests.items() if k in old and old[k] != v)
    if changed:
        raise SwmctlError(f"{folder}: the {', '.join(changed)} weights changed since this evaluation began "
                          "(another checkpoint); use another --out")
    write_json_atomic(path, {**old, **digests})
