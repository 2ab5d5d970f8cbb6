"""Atomic file writes: write to a temp file in the same folder, fsync, then rename."""

from __future__ import annotations

import json
import os
import re
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".partial") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it is renamed onto ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was, so a crash
    never leaves a torn file behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give outputs the usual mode
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_json_atomic(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as pretty JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=False) + "\n")


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


@contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary folder next to ``path``; on success it replaces ``path`` (a checkpoint
    folder), so ``path`` is always the old folder or the complete new one, never a mix."""
    import shutil

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        yield tmp
        mask = _umask()  # mkdtemp makes a 0700 folder and some writers 0600 files
        os.chmod(tmp, 0o777 & ~mask)
        for f in tmp.rglob("*"):
            os.chmod(f, (0o777 if f.is_dir() else 0o666) & ~mask)
        old = None
        if path.exists():
            old = path.with_name(f".{path.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(path, old)
        os.replace(tmp, path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


_YAML_LOADER: Any = None


def yaml_load(text: str) -> Any:
    """``yaml.safe_load`` that reads exponent floats without a dot (``1e-4``, ``3E5``) as numbers.

    PyYAML implements YAML 1.1, whose floats need a dot (``1.0e-4``): ``lr: 1e-4`` would be the
    string "1e-4". Every YAML swmctl reads (configs, task specs, templates, ``--set`` values)
    goes through here."""
    global _YAML_LOADER
    import yaml

    if _YAML_LOADER is None:
        class Loader(yaml.SafeLoader):
            pass

        Loader.add_implicit_resolver(  # copies SafeLoader's resolvers first: SafeLoader is untouched
            "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
            list("-+0123456789"))
        _YAML_LOADER = Loader
    return yaml.load(text, Loader=_YAML_LOADER)  # noqa: S506 (a SafeLoader subclass)


def read_yaml_mapping(path: str | os.PathLike, what: str = "config") -> dict[str, Any]:
    """A YAML file holding a mapping (empty file: {}); unreadable or malformed files raise one line."""
    import yaml

    from swmctl.errors import SwmctlError

    p = Path(path)
    try:
        data = yaml_load(p.read_text()) or {}
    except OSError as e:
        raise SwmctlError(f"cannot read {what} {p}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise SwmctlError(f"malformed YAML in {p}: {str(e).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise SwmctlError(f"{what} {p} must be a mapping of options")
    return data
