"""Output paths checked before any work starts: what kind of swmctl folder a path holds, and
whether a command may write there.

Each tool writes one kind of folder, recognised by its marker files. A command refuses an
``--out`` that is a file, that lies under a file, or that holds another tool's output (a
collection written into a run folder, a SAQA set into a collection); it may resume its own kind.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from swmctl.errors import SwmctlError

# kind -> marker names (files or folders directly inside the folder)
MARKERS: dict[str, tuple[str, ...]] = {
    "collection": ("manifest.json", "staging"),
    "SAQA dataset": ("meta.json", "saqa.parquet"),
    "world-model run": ("trainer_state.pt",),
    "policy run": ("split.json",),
    "checkpoint": ("model.safetensors", "swm.json"),
    "evaluation": ("eval_config.json", "eval_info.json", "episodes"),
}


def folder_kinds(path: str | os.PathLike) -> dict[str, str]:
    """The kinds of swmctl output found in ``path``: kind -> the first marker seen."""
    p = Path(path)
    found: dict[str, str] = {}
    if not p.is_dir():
        return found
    for kind, names in MARKERS.items():
        for n in names:
            if (p / n).exists():
                found[kind] = n
                break
    if "collection" not in found and any(p.glob("shard_*.hdf5")):
        found["collection"] = next(iter(sorted(p.glob("shard_*.hdf5")))).name
    if "world-model run" not in found and "policy run" not in found and (p / "last").is_dir():
        kind = RUN_FORMATS.get(_checkpoint_format(p / "last" / "config.json"))
        if kind is None:
            kind = "policy run" if (p / "last" / "trainer_state.pt").is_file() else "world-model run"
        found[kind] = "last/"
    return found


# the ``format`` of a run's last/config.json -> its kind: the three trainers that keep their resume
# state inside last/ write the same files, so the checkpoint's own format tells them apart
RUN_FORMATS: dict[str, str] = {"swmctl-diffusion-policy": "policy run", "swmctl-idql": "IDQL run",
                               "swmctl-avd": "AVD run"}


def _checkpoint_format(config: Path) -> str | None:
    """The ``format`` field of a checkpoint's config.json (None: absent, unreadable or not a string)."""
    try:
        meta = json.loads(config.read_text())
    except (OSError, ValueError):
        return None
    fmt = meta.get("format") if isinstance(meta, dict) else None
    return fmt if isinstance(fmt, str) else None


def _a(noun: str) -> str:
    return f"{'an' if noun[0].lower() in 'aeiou' else 'a'} {noun}"


def _check_parents(p: Path, option: str) -> None:
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise SwmctlError(f"{option} {p}: {parent} is a file, not a folder")
            return


def check_out_folder(path: str | os.PathLike, kind: str, option: str = "--out") -> Path:
    """Refuse an output folder that is a file, lies under a file or holds another kind of output."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise SwmctlError(f"{option} {p} is a file, not a folder")
    _check_parents(p, option)
    for other, marker in folder_kinds(p).items():
        if other != kind:
            raise SwmctlError(f"{option} {p} holds {_a(other)} (it has {marker}); {_a(kind)} goes into a new folder "
                              "or one of its own kind: use another folder")
    return p


def check_out_file(path: str | os.PathLike, suffix: str, magic: bytes, option: str = "--out") -> Path:
    """Refuse an output file with the wrong suffix, that is a folder, lies under a file, sits in
    another tool's output folder, or exists and is not a file of this kind (``magic`` bytes)."""
    p = Path(path)
    if p.suffix != suffix:
        raise SwmctlError(f"{option} {p} must end in {suffix}")
    if p.is_dir():
        raise SwmctlError(f"{option} {p} is a folder, not a file")
    _check_parents(p, option)
    kinds = folder_kinds(p.parent)
    if kinds:
        kind, marker = next(iter(kinds.items()))
        raise SwmctlError(f"{option} {p} is inside {_a(kind)} (it has {marker}); write it elsewhere")
    if p.exists():
        with open(p, "rb") as f:
            head = f.read(len(magic))
        if head != magic:
            raise SwmctlError(f"{option} {p} exists and is not a {suffix} file; refusing to overwrite it")
    return p
