"""Trajectory storage: HDF5 shards in the robomimic layout plus a JSON manifest.

Layout of a collection folder::

    DIR/manifest.json              what was collected, and where each episode lives
    DIR/shard_00000.hdf5           data/demo_K/{obs/rgb, actions, states/<key>} + attrs
    DIR/staging/ep_0000042.hdf5    finished episodes not yet packed into a shard

Every file is written atomically (temp file + rename), so an interrupted collection loses at
most the episode in flight. ``obs/rgb`` and ``states/*`` hold T + 1 entries (the observation
after the last action included); ``actions`` holds T.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import h5py
import numpy as np

from swmctl.data.episode import BranchSet, Episode
from swmctl.data.manifest import load_manifest
from swmctl.errors import SwmctlError
from swmctl.utils.io import atomic_path, write_json_atomic

FORMAT_NAME = "swmctl-trajectories"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
STAGING = "staging"
# gzip (level 4) is readable everywhere h5py is; frames are chunked one per chunk so that a
# SAQA loader can read single frames without decompressing the whole episode.
RGB_COMPRESSION = {"compression": "gzip", "compression_opts": 4}


def _attr_value(v: Any) -> Any:
    """HDF5-storable form of a metadata value (containers become JSON strings)."""
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    if v is None:
        return ""
    if isinstance(v, (np.generic,)):
        return v.item()
    return v


def write_episode_group(group: h5py.Group, ep: Episode) -> None:
    """Write ``ep`` into an (empty) ``demo_K`` group."""
    t, h, w, _ = ep.rgb.shape
    obs = group.create_group("obs")
    obs.create_dataset("rgb", data=ep.rgb, chunks=(1, h, w, 3), **RGB_COMPRESSION)
    group.create_dataset("actions", data=np.asarray(ep.actions, dtype=np.float32))
    states = group.create_group("states")
    for k, v in ep.states.items():
        states.create_dataset(k, data=np.asarray(v))
    attrs = dict(ep.attrs)
    attrs["seed"] = int(ep.seed)
    group.attrs["num_samples"] = ep.num_steps
    group.attrs["meta_json"] = json.dumps(attrs, default=_json_default)
    for k, v in attrs.items():
        group.attrs[k] = _attr_value(v)
    if ep.branches is not None and len(ep.branches):
        write_branches(group.create_group("branches"), ep.branches)


def write_branches(group: h5py.Group, br: BranchSet) -> None:
    """``branches/{start, kind, actions, states/<key>}`` plus the kind names (JSON attribute)."""
    group.create_dataset("start", data=br.start)
    group.create_dataset("kind", data=br.kind)
    group.create_dataset("actions", data=br.actions, compression="gzip", compression_opts=4)
    states = group.create_group("states")
    for k, v in br.states.items():
        states.create_dataset(k, data=v, compression="gzip", compression_opts=4)
    group.attrs["kinds"] = json.dumps(list(br.kinds))


def read_branches(group: h5py.Group) -> BranchSet | None:
    """The episode group's branches, or None when it has none."""
    if "branches" not in group:
        return None
    g = group["branches"]
    return BranchSet(start=g["start"][()], kind=g["kind"][()], actions=g["actions"][()],
                     states={k: g["states"][k][()] for k in g["states"]},
                     kinds=tuple(json.loads(g.attrs["kinds"])))


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_episode_group(group: h5py.Group, with_rgb: bool = True, with_branches: bool = True) -> Episode:
    meta = json.loads(group.attrs["meta_json"])
    actions = group["actions"][()]
    rgb = group["obs/rgb"][()] if with_rgb else np.zeros((len(actions) + 1, 1, 1, 3), np.uint8)
    states = {k: group["states"][k][()] for k in group["states"]}
    return Episode(seed=int(meta["seed"]), rgb=rgb, actions=actions, states=states, attrs=meta,
                   branches=read_branches(group) if with_branches else None)


def write_episode_file(path: str | os.PathLike, ep: Episode) -> None:
    """Write one episode as a one-demo robomimic file, atomically."""
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            data = f.create_group("data")
            data.attrs["total"] = ep.num_steps
            write_episode_group(data.create_group("demo_0"), ep)


def assemble_shard(path: str | os.PathLike, episode_files: list[Path], env_meta: dict[str, Any]) -> list[tuple[int, str]]:
    """Pack single-episode files into one shard (raw chunk copy, no recompression).

    Returns ``(seed, demo_key)`` for each packed episode, in order.
    """
    packed: list[tuple[int, str]] = []
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as out:
            data = out.create_group("data")
            data.attrs["env_args"] = json.dumps(env_meta)
            total = 0
            for k, src_path in enumerate(episode_files):
                key = f"demo_{k}"
                with h5py.File(src_path, "r") as src:
                    src.copy(src["data/demo_0"], data, name=key)
                    seed = int(json.loads(src["data/demo_0"].attrs["meta_json"])["seed"])
                    total += int(src["data/demo_0"].attrs["num_samples"])
                packed.append((seed, key))
            data.attrs["total"] = total
    return packed


@dataclass(frozen=True)
class EpisodeRef:
    seed: int
    file: str  # relative to the collection folder
    demo: str
    num_steps: int
    success: bool


class TrajectoryStore:
    """Read access to a collection folder (its manifest and shards)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        mpath = self.root / MANIFEST
        if not self.root.is_dir():
            raise SwmctlError(f"no such collection folder: {self.root}")
        if not mpath.is_file():
            raise SwmctlError(f"{self.root} is not a swmctl collection (no {MANIFEST}); run 'swmctl collect' first")
        self.manifest = load_manifest(self.root)  # structure and types checked
        self.refs: dict[int, EpisodeRef] = {}
        for seed, e in self.manifest.get("episodes", {}).items():
            self.refs[int(seed)] = EpisodeRef(int(seed), e["file"], e["demo"], int(e["num_steps"]), bool(e["success"]))
        self._handles: dict[str, h5py.File] = {}

    @property
    def config(self) -> dict[str, Any]:
        return self.manifest.get("config", {})

    @property
    def seeds(self) -> list[int]:
        return sorted(self.refs)

    def __len__(self) -> int:
        return len(self.refs)

    def _file(self, rel: str) -> h5py.File:
        f = self._handles.get(rel)
        if f is None:
            path = self.root / rel
            try:
                f = h5py.File(path, "r")
            except OSError as e:
                raise SwmctlError(f"cannot read {path}: {e}") from None
            self._handles[rel] = f
        return f

    def group(self, seed: int) -> h5py.Group:
        ref = self.refs.get(int(seed))
        if ref is None:
            raise SwmctlError(f"seed {seed} is not in the collection {self.root}")
        return self._file(ref.file)["data"][ref.demo]

    def load(self, seed: int, with_rgb: bool = True, with_branches: bool = True) -> Episode:
        return read_episode_group(self.group(seed), with_rgb=with_rgb, with_branches=with_branches)

    def branches(self, seed: int) -> BranchSet | None:
        """The counterfactual branches of one episode (None if it was collected without)."""
        return read_branches(self.group(seed))

    def frames(self, seed: int, index: int | slice | np.ndarray) -> np.ndarray:
        """Read some frames of one episode without loading the rest."""
        return self.group(seed)["obs/rgb"][index]

    def __iter__(self) -> Iterator[Episode]:
        for s in self.seeds:
            yield self.load(s)

    def close(self) -> None:
        for f in self._handles.values():
            f.close()
        self._handles.clear()

    def __enter__(self) -> "TrajectoryStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def new_manifest(config: dict[str, Any]) -> dict[str, Any]:
    return {"format": FORMAT_NAME, "version": FORMAT_VERSION, "env": config.get("env"), "config": config,
            "shards": [], "episodes": {}}


def save_manifest(root: Path, manifest: dict[str, Any]) -> None:
    write_json_atomic(root / MANIFEST, manifest)
