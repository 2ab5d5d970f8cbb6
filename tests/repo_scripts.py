"""Load a script of benchmarks/ or scripts/ (folders that are not packages) as a module, for the tests."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[1]


def load_repo_script(relpath: str, name: str | None = None) -> ModuleType:
    """The script at ``REPO/relpath``, executed afresh as module ``name`` (default ``<stem>_script``)."""
    path = REPO / relpath
    name = name or f"{path.stem}_script"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses look their module up while the class is built
    spec.loader.exec_module(mod)
    return mod
