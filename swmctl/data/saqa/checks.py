"""Checks at the boundary of SAQA generation and reading: the collections given to make-saqa,
their states, and the ``meta.json`` of an existing dataset."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from swmctl.data.manifest import check_format, require_field
from swmctl.errors import SwmctlError


def check_one_world(data_dirs: Sequence[str | os.PathLike]) -> None:
    """``swmctl make-saqa`` builds one world's dataset (a world model is trained per world); the
    library's ``make_saqa`` still accepts several (its tests mix worlds on purpose)."""
    from swmctl.data.manifest import load_manifest

    worlds: dict[str, str] = {}
    for d in data_dirs:
        if (Path(d) / "manifest.json").is_file():
            worlds.setdefault(load_manifest(d)["config"]["env"], str(d))
    if len(worlds) > 1:
        desc = ", ".join(f"{w} ({p})" for w, p in worlds.items())
        raise SwmctlError(f"the collections are of different worlds: {desc}; a SAQA dataset holds one world")


def check_collections(collections: Sequence[tuple[Any, str, bool]], rule: Any) -> None:
    """``--test-seeds`` must name at least one episode of the collections."""
    if rule.test_seeds is not None:
        seeds = {s for store, _, _ in collections for s in store.seeds}
        if not seeds & set(rule.test_seeds):
            raise SwmctlError(f"--test-seeds matches no episode of the collections (their seeds: "
                              f"{min(seeds)}..{max(seeds)}); the test split would be empty")


def check_finite_states(states: dict[str, np.ndarray], where: str) -> None:
    """Privileged states are the labels: a NaN or infinite value would answer questions wrongly."""
    for k, v in states.items():
        a = np.asarray(v)
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            bad = int(np.argwhere(~np.isfinite(a))[0][0])
            raise SwmctlError(f"{where}: state {k!r} holds NaN or infinite values (first at step {bad})")


def check_meta(meta: Any, mpath: str | os.PathLike, format_name: str) -> dict[str, Any]:
    """``meta`` if it has the layout make-saqa writes (the fields readers use), else one line."""
    from swmctl.envs import WORLD_MODULES

    where = str(mpath)
    check_format(meta, where, "a SAQA dataset description", format_name)
    cols = require_field(where, meta, "collections", list, "a list")
    if not cols:
        raise SwmctlError(f"{where}: field 'collections' is empty")
    for k, c in enumerate(cols):
        at = f"{where}: collections[{k}]"
        if not isinstance(c, dict):
            raise SwmctlError(f"{at} must be a mapping")
        require_field(at, c, "path", str, "a folder")
        env = require_field(at, c, "env", str, "a world name")
        if env not in WORLD_MODULES:
            raise SwmctlError(f"{at}: field 'env' names an unknown world {env!r}")
        require_field(at, c, "ood", bool, "true or false")
    for key in ("rows", "episodes"):
        if require_field(where, meta, key, int, "an integer") < 0:
            raise SwmctlError(f"{where}: field {key!r} must be >= 0")
    by_split = require_field(where, meta, "rows_by_split", dict, "a mapping")
    for s, n in by_split.items():
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise SwmctlError(f"{where}: rows_by_split[{s!r}] must be an integer >= 0, got {n!r}")
    require_field(where, meta, "parquet", str, "a file name")
    require_field(where, meta, "options", dict, "a mapping")
    return meta


def check_test_split(saqa_dir: Path, n_test: int) -> None:
    """Training measures itself on the test split: an empty one fails before training starts."""
    if n_test == 0:
        raise SwmctlError(f"{saqa_dir} has no test rows (meta.json rows_by_split); re-run make-saqa with "
                          "--test-seeds naming some of its episodes, or --test-fraction > 0")
