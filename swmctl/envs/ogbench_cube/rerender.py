"""An OGBench collection again, its frames rendered on random floors (``swmctl collect --random-floor``).

OGBench frames are a function of the stored states (they are rendered after the physics, see
:mod:`swmctl.envs.ogbench_cube.world`), so an existing collection can get the floors of
``--random-floor`` without simulating anything: the same seeds, actions, states and branches,
the frames rendered again on each episode's random floor. The copy's manifest is that of
``swmctl collect ... --random-floor`` with the source's options, so the two are interchangeable
(and ``swmctl collect`` with those options resumes or extends the copy). Resumable like a
collection: episodes already in ``out`` are skipped.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from swmctl.data.collect import open_collection, pack_pending, staged_episode
from swmctl.data.manifest import load_manifest
from swmctl.data.store import MANIFEST, TrajectoryStore, write_episode_file
from swmctl.envs import CollectConfig, get_world
from swmctl.errors import SwmctlError


@dataclass
class RerenderReport:
    out: Path
    requested: int
    skipped: int = 0  # already in ``out``
    rendered: int = 0
    frames: int = 0
    wall_s: float = 0.0
    interrupted: bool = False


def random_floor_config(src_cfg: CollectConfig) -> CollectConfig:
    """The config of the copy: the source's, on random floors (checked by the OGBench world)."""
    if src_cfg.env != "ogbench":
        raise SwmctlError(f"only OGBench collections can be rendered on random floors, not {src_cfg.env!r}")
    if src_cfg.extra.get("floor") == "random":
        raise SwmctlError("the collection is already on random floors")
    if src_cfg.extra.get("render", "replay") == "inline":
        raise SwmctlError("the collection's frames were rendered inline (OGBench's visual env); "
                          "only replay-rendered collections can be rendered again")
    return get_world("ogbench").check_config(replace(src_cfg, extra={**src_cfg.extra, "floor": "random"}))


def rerender_random_floors(src: str | os.PathLike, out: str | os.PathLike, episodes_per_shard: int = 50,
                           on_episode: Callable[[int], None] | None = None) -> RerenderReport:
    """Write ``out``: the collection ``src`` with every episode's frames on its random floor."""
    from swmctl.envs.ogbench_cube.render import render_states
    from swmctl.envs.ogbench_cube.world import background, episode_floor

    src, out = Path(src), Path(out)
    if not (src / MANIFEST).is_file():
        raise SwmctlError(f"{src} is not a collection (no {MANIFEST}; make one with 'swmctl collect')")
    if src.resolve() == out.resolve():
        raise SwmctlError("--out must be another folder than the source collection")
    cfg = random_floor_config(CollectConfig.from_dict(load_manifest(src)["config"]))
    manifest, staged = open_collection(out, cfg)
    env_meta = get_world("ogbench").env_meta(cfg)
    pending = list(staged.values())
    fast = cfg.extra["render"] == "replay"
    t0 = time.perf_counter()
    with TrajectoryStore(src) as store:
        seeds = store.seeds
        done = {int(s) for s in manifest["episodes"]} | set(staged)
        report = RerenderReport(out=out, requested=len(seeds), skipped=len(done & set(seeds)))
        try:
            for seed in (s for s in seeds if s not in done):
                ep = store.load(seed)
                floor = episode_floor(cfg, seed)
                ep.rgb = render_states(ep.states, ood=False, fast=fast, size=ep.rgb.shape[1], floor=floor)
                ep.attrs.update(background=background(cfg), floor_rgb=[list(c) for c in floor])
                write_episode_file(staged_episode(out, seed), ep)
                pending.append(staged_episode(out, seed))
                report.rendered += 1
                report.frames += len(ep.rgb)
                pack_pending(out, manifest, pending, env_meta, episodes_per_shard)
                if on_episode is not None:
                    on_episode(seed)
        except KeyboardInterrupt:  # finished episodes are staged; the next run packs them
            report.interrupted = True
    if not report.interrupted:
        pack_pending(out, manifest, pending, env_meta, episodes_per_shard, rest=True)
    report.wall_s = time.perf_counter() - t0
    return report
