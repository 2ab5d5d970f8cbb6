"""The loader's checks of a world-model checkpoint folder: every file a load reads, checked for
structure and types first, so a corrupt or foreign folder fails in one line naming the file.

A checkpoint holds ``config.json`` (the network), ``model.safetensors`` (weights), ``swm.json``
(world, camera size, backbone), ``action_stats.json`` and, for the embedded backbone, the
tokenizer (``tokenizer.json`` and its config files).
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from typing import Any

from swmctl.data.manifest import read_json
from swmctl.errors import SwmctlError
from swmctl.utils.schema import check_against_defaults

BACKBONES = ("embedded", "paligemma")


def check_safetensors(path: Path) -> None:
    """The header is valid JSON and every tensor's bytes lie inside the file (not truncated)."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(8)
            if len(head) < 8:
                raise SwmctlError(f"{path} is empty or truncated ({size} bytes)")
            n = struct.unpack("<Q", head)[0]
            if n > 100_000_000:
                raise SwmctlError(f"{path} is not a safetensors file (header length {n})")
            if n > size - 8:
                raise SwmctlError(f"{path} is truncated: {size} bytes, its header alone needs {8 + n}")
            header = json.loads(f.read(n))
    except OSError as e:
        raise SwmctlError(f"cannot read {path}: {e.strerror}") from None
    except (ValueError, UnicodeDecodeError):
        raise SwmctlError(f"{path} is not a safetensors file (its header is not JSON)") from None
    if not isinstance(header, dict):
        raise SwmctlError(f"{path} is not a safetensors file (its header is not a mapping)")
    end = 0
    for name, t in header.items():
        if name == "__metadata__":
            continue
        off = t.get("data_offsets") if isinstance(t, dict) else None
        if not (isinstance(off, list) and len(off) == 2 and all(isinstance(o, int) for o in off)):
            raise SwmctlError(f"{path}: tensor {name!r} has no valid data_offsets")
        end = max(end, off[1])
    if 8 + n + end > size:
        raise SwmctlError(f"{path} is truncated: {size} bytes, its header needs {8 + n + end}")


def check_swm_meta(meta: Any, mpath: Path) -> dict[str, Any]:
    from swmctl.model.train import WORLD_IO

    if not isinstance(meta, dict):
        raise SwmctlError(f"{mpath} must be a JSON object, got {type(meta).__name__}")
    world = meta.get("world")
    if world not in WORLD_IO:
        raise SwmctlError(f"{mpath}: field 'world' must be one of {', '.join(WORLD_IO)}, got {world!r}")
    size = meta.get("source_image_size")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                               and v > 0 for v in size)):
        raise SwmctlError(f"{mpath}: field 'source_image_size' must be [height, width], got {size!r}")
    backbone = meta.get("backbone", "embedded")
    if backbone not in BACKBONES:
        raise SwmctlError(f"{mpath}: field 'backbone' must be one of {', '.join(BACKBONES)}, got {backbone!r}")
    return meta


def check_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Check a checkpoint folder before loading it; returns its ``swm.json``."""
    from swmctl.model.embedded import EmbeddedSWMConfig
    from swmctl.utils.schema import init_defaults

    p = Path(path)
    for name in ("config.json", "model.safetensors", "swm.json"):
        if not (p / name).is_file():
            raise SwmctlError(f"{p} is not a swmctl world-model checkpoint ({name} missing)")
    meta = check_swm_meta(read_json(p / "swm.json", "model description"), p / "swm.json")
    cfg = read_json(p / "config.json", "model config")
    if not isinstance(cfg, dict):
        raise SwmctlError(f"{p / 'config.json'} must be a JSON object, got {type(cfg).__name__}")
    if meta.get("backbone", "embedded") == "embedded":
        defaults = init_defaults(EmbeddedSWMConfig)
        check_against_defaults({k: v for k, v in cfg.items() if k in defaults},
                               {**defaults, "image_size": [90, 160]}, str(p / "config.json"))
        for k in ("vocab_size", "d_model", "conv_channels", "n_heads", "max_actions", "max_question_len"):
            if k in cfg and cfg[k] < 1:
                raise SwmctlError(f"{p / 'config.json'}: field {k!r} must be >= 1, got {cfg[k]}")
        tok = p / "tokenizer.json"
        if not tok.is_file():
            raise SwmctlError(f"no tokenizer in {p} (tokenizer.json missing)")
        if not isinstance(read_json(tok, "tokenizer"), dict):
            raise SwmctlError(f"{tok} must be a JSON object")
    check_safetensors(p / "model.safetensors")
    stats = read_json(p / "action_stats.json", "action statistics")
    if not (isinstance(stats, dict) and all(isinstance(stats.get(k), list) and stats[k]
                                            and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                    for v in stats[k]) for k in ("low", "high"))):
        raise SwmctlError(f"{p / 'action_stats.json'}: fields 'low' and 'high' must be lists of numbers")
    return meta


def resolve_checkpoint(path: Path | None) -> Path:
    """A run folder (its ``best/`` checkpoint) or a checkpoint folder itself."""
    if path is None:
        raise SwmctlError("--model RUN_DIR is required (a folder made by 'swmctl train')")
    p = Path(path)
    if not p.exists():
        raise SwmctlError(f"no such model folder: {p}")
    for cand in (p / "best", p / "last", p):
        if any((cand / f).exists() for f in ("model.safetensors", "config.json", "swm.json")):
            check_checkpoint(cand)  # an incomplete best/ is an error, not a silent fall-back to last/
            return cand
    raise SwmctlError(f"{p} holds no world-model checkpoint (model.safetensors)")
