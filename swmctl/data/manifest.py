"""The loader of a collection's ``manifest.json``: structure and types checked, one line per fault."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from swmctl.errors import SwmctlError

FORMAT_NAME = "swmctl-trajectories"  # also swmctl.data.store.FORMAT_NAME


def read_json(path: Path, what: str) -> Any:
    """A JSON file's value; unreadable or malformed files raise one line naming the file."""
    try:
        text = path.read_text()
    except OSError as e:
        raise SwmctlError(f"cannot read {what} {path}: {e.strerror}") from None
    except UnicodeDecodeError:
        raise SwmctlError(f"corrupt {what} {path}: not a text file") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise SwmctlError(f"corrupt {what} {path}: {e}") from None


def require_field(where: str, obj: dict[str, Any], key: str, tp: type | tuple[type, ...], name: str) -> Any:
    """``obj[key]`` if present and of type ``tp`` (``name`` describes it in the error), else one line."""
    if key not in obj:
        raise SwmctlError(f"{where}: field {key!r} is missing")
    v = obj[key]
    if not isinstance(v, tp) or (isinstance(v, bool) and tp is int):
        raise SwmctlError(f"{where}: field {key!r} must be {name}, got {v!r}"[:300])
    return v


def check_format(obj: Any, where: str, what: str, format_name: str) -> None:
    """``obj`` is a JSON object whose ``format`` field is ``format_name``, else one line."""
    if not isinstance(obj, dict):
        raise SwmctlError(f"{where} is not {what} (a JSON object expected, got {type(obj).__name__})")
    if obj.get("format") != format_name:
        raise SwmctlError(f"{where} is not {what} (field 'format' is {obj.get('format')!r})")


def check_manifest(manifest: Any, mpath: str | os.PathLike) -> dict[str, Any]:
    """``manifest`` if it has the layout ``swmctl collect`` writes, else one line naming the field."""
    where = str(mpath)
    check_format(manifest, where, "a swmctl trajectory manifest", FORMAT_NAME)
    cfg = require_field(where, manifest, "config", dict, "a mapping")
    require_field(f"{where}: config", cfg, "env", str, "a world name")  # which worlds exist: the consumer says
    for k, shard in enumerate(require_field(where, manifest, "shards", list, "a list")):
        at = f"{where}: shards[{k}]"
        if not isinstance(shard, dict):
            raise SwmctlError(f"{at} must be a mapping")
        require_field(at, shard, "file", str, "a file name")
        seeds = require_field(at, shard, "seeds", list, "a list of seeds")
        if not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
            raise SwmctlError(f"{at}: field 'seeds' must hold integers")
    for seed, e in require_field(where, manifest, "episodes", dict, "a mapping").items():
        at = f"{where}: episodes[{seed!r}]"
        try:
            int(seed)
        except ValueError:
            raise SwmctlError(f"{where}: episode key {seed!r} is not a seed") from None
        if not isinstance(e, dict):
            raise SwmctlError(f"{at} must be a mapping")
        f = require_field(at, e, "file", str, "a file name")
        if Path(f).is_absolute() or ".." in Path(f).parts:
            raise SwmctlError(f"{at}: field 'file' must be a name inside the collection, got {f!r}")
        require_field(at, e, "demo", str, "a group name")
        if require_field(at, e, "num_steps", int, "an integer") < 0:
            raise SwmctlError(f"{at}: field 'num_steps' must be >= 0")
        require_field(at, e, "success", bool, "true or false")
    return manifest


def load_manifest(root: str | os.PathLike) -> dict[str, Any]:
    """Read and check ``root/manifest.json``."""
    mpath = Path(root) / "manifest.json"
    return check_manifest(read_json(mpath, "manifest"), mpath)
