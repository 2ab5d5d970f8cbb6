"""Fingerprints of the weights an evaluation loads.

An evaluation folder resumes by its settings, and its settings name checkpoints by path. A model
retrained into the same folder, or a package whose shipped model was replaced, keeps the path:
without the weights' own fingerprint a resumed evaluation would silently mix episodes of two
models. ``eval_weights.json`` records a sha256 per checkpoint; a resume whose weights differ is an
error.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from swmctl.errors import SwmctlError
from swmctl.data.manifest import read_json
from swmctl.utils.io import write_json_atomic

FILE = "eval_weights.json"


def weights_digest(path: str | Path) -> str | None:
    """sha256 over the ``*.safetensors`` files (names and bytes) of the checkpoint that a run folder
    loads (``best/``, else ``last/``, else the folder itself, as the loaders choose); None if there
    are none (the loaders report such a folder themselves)."""
    p = Path(path)
    for cand in (p / "best", p / "last", p):
        files = sorted(cand.glob("*.safetensors")) if cand.is_dir() else []
        if files:
            h = hashlib.sha256()
            for f in files:
                h.update(f.name.encode())
                with open(f, "rb") as fh:
                    for block in iter(lambda: fh.read(1 << 20), b""):
                        h.update(block)
            return h.hexdigest()
    return None


def checkpoint_digests(model: str | None, policies: list[str], avd: str | None) -> dict[str, str]:
    """The weights' digests of an evaluation's world model, base policies and AVD, by role."""
    named: dict[str, Any] = {"model": model, "avd": avd}
    named.update({("policy" if i == 0 and len(policies) == 1 else f"policy_{i}"): p for i, p in enumerate(policies)})
    out = {}
    for role, path in named.items():
        digest = weights_digest(path) if path else None
        if digest:
            out[role] = digest
    return out


def check_and_record(folder: Path, digests: dict[str, str]) -> None:
    """Raise if ``folder`` recorded other weights for a role; then record ``digests``. Folders
    written before the fingerprints existed cannot be checked: their record starts now."""
    path = folder / FILE
    old = read_json(path, "checkpoint fingerprints") if path.exists() else {}
    if not isinstance(old, dict):
        raise SwmctlError(f"{path}: expected a JSON object of checkpoint fingerprints")
    changed = sorted(k for k, v in digests.items() if k in old and old[k] != v)
    if changed:
        raise SwmctlError(f"{folder}: the {', '.join(changed)} weights changed since this evaluation began "
                          "(same path, other checkpoint); use another --out")
    write_json_atomic(path, {**old, **digests})
