"""``swmctl collect``: run a policy over many seeds in parallel, resumably, into HDF5 shards."""

from __future__ import annotations

import os
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import h5py

from swmctl.data.store import (
    MANIFEST,
    STAGING,
    assemble_shard,
    new_manifest,
    save_manifest,
    write_episode_file,
)
from swmctl.data.collect_checks import check_collect_options, config_difference, refuse_foreign_shards
from swmctl.data.manifest import load_manifest
from swmctl.envs import CollectConfig, get_world
from swmctl.errors import SwmctlError
from swmctl.utils.outdirs import check_out_folder
from swmctl.utils.worker_pool import worker_pool

_STAGED = re.compile(r"^ep_(\d+)\.hdf5$")
_SHARD = re.compile(r"^shard_(\d+)\.hdf5$")


@dataclass
class CollectReport:
    out: Path
    requested: int
    skipped: int = 0  # already in the collection before this run
    collected: int = 0
    successes: int = 0  # among the episodes collected by this run
    steps: int = 0
    branches: int = 0  # counterfactual branches rolled out by this run
    branch_states: int = 0  # their simulated steps
    branch_s: float = 0.0  # summed over workers
    wall_s: float = 0.0
    episode_s: float = 0.0  # summed over workers
    render_s: float = 0.0
    physics_s: float = 0.0
    interrupted: bool = False
    seed_success: dict[int, bool] = field(default_factory=dict)

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def branch_states_per_s(self) -> float:
        """Branch steps simulated per second of branching (per worker)."""
        return self.branch_states / self.branch_s if self.branch_s > 0 else 0.0

    @property
    def render_share(self) -> float:
        return self.render_s / self.episode_s if self.episode_s > 0 else 0.0

    @property
    def success_rate(self) -> float:
        return self.successes / self.collected if self.collected else 0.0


# --- worker side -------------------------------------------------------------------------------

_WORLD_CACHE: dict[str, Any] = {}
_PROPOSERS: dict[tuple[str, str | None], Any] = {}


def load_trunk_proposer(cfg: CollectConfig) -> Any:
    """What drives a proposed trunk: a base policy (``--policy diffusion``) or a world model's
    planning agent (``--policy planner``), from ``cfg.policy_run``."""
    if cfg.policy == "planner":
        from swmctl.planning.trunk import PlannerProposer

        assert cfg.task is not None  # the world's check_config
        # the eval's plan length (16), whatever the branches' length
        return PlannerProposer(cfg.policy_run, cfg.env, cfg.task, base_run=cfg.planner_base)  # type: ignore[arg-type]
    from swmctl.policies.proposer import load_proposer

    return load_proposer(cfg.policy_run, cfg.env, cfg.branch_horizon)  # type: ignore[arg-type]


def _proposer(cfg: CollectConfig) -> Any:
    """The trunk's proposer of ``--policy diffusion | planner`` (loaded once per worker)."""
    if not cfg.policy_run:
        return None
    key = (cfg.policy_run, cfg.planner_base)
    p = _PROPOSERS.get(key)
    if p is None:
        import torch

        torch.set_num_threads(1)  # collect workers run side by side
        p = _PROPOSERS[key] = load_trunk_proposer(cfg)
    return p


def _worker_init() -> None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "LP_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def _run_one(job: tuple[dict[str, Any], int, str]) -> dict[str, Any]:
    cfg_dict, seed, out = job
    cfg = CollectConfig.from_dict(cfg_dict)
    world = _WORLD_CACHE.get(cfg.env)
    if world is None:
        world = _WORLD_CACHE[cfg.env] = get_world(cfg.env)
    proposer = _proposer(cfg)
    ep, timings = (world.collect_episode(cfg, seed, proposer=proposer) if proposer is not None
                   else world.collect_episode(cfg, seed))
    write_episode_file(staged_episode(Path(out), seed), ep)
    return {"seed": seed, "success": bool(ep.attrs.get("success", False)), "steps": ep.num_steps,
            "total": timings.total, "render": timings.render, "physics": timings.physics,
            "branches": len(ep.branches) if ep.branches is not None else 0,
            "branch_states": timings.branch_states, "branch_s": timings.branch}


# --- parent side -------------------------------------------------------------------------------


def _recover(out: Path, manifest: dict[str, Any]) -> dict[int, Path]:
    """Bring the folder to a consistent state after a crash; return staged episodes by seed."""
    listed = {s["file"] for s in manifest["shards"]}
    for p in out.iterdir():
        if _SHARD.match(p.name) and p.name not in listed:
            p.unlink()  # packed but the manifest never saw it: its episodes are still staged
        elif p.name.startswith(".") and p.name.endswith(".partial"):
            p.unlink()
    staged: dict[int, Path] = {}
    for p in (out / STAGING).iterdir():
        m = _STAGED.match(p.name)
        if p.name.endswith(".partial"):
            p.unlink()  # an episode that was in flight when the run died
        elif m:
            seed = int(m.group(1))
            if str(seed) in manifest["episodes"]:
                p.unlink()  # packed already; the delete after packing was interrupted
            else:
                staged[seed] = p
    return staged


def _pack(out: Path, manifest: dict[str, Any], files: list[Path], env_meta: dict[str, Any]) -> None:
    name = f"shard_{len(manifest['shards']):05d}.hdf5"
    files = sorted(files)
    packed = assemble_shard(out / name, files, env_meta)
    summaries = {}
    with h5py.File(out / name, "r") as f:
        for seed, key in packed:
            g = f["data"][key]
            summaries[seed] = {"file": name, "demo": key, "num_steps": int(g.attrs["num_samples"]),
                               "success": bool(g.attrs.get("success", False))}
    manifest["shards"].append({"file": name, "seeds": [s for s, _ in packed]})
    manifest["episodes"].update({str(s): v for s, v in summaries.items()})
    save_manifest(out, manifest)
    for p in files:
        p.unlink(missing_ok=True)


def staged_episode(out: Path, seed: int) -> Path:
    """Where a finished episode waits in ``out``'s staging folder until it is packed."""
    return out / STAGING / f"ep_{seed:07d}.hdf5"


def open_collection(out: Path, cfg: CollectConfig) -> tuple[dict[str, Any], dict[int, Path]]:
    """Create ``out`` for ``cfg``'s episodes, or reopen it after checking that it holds the same
    collection, and recover its staging after a crash: (the manifest, staged episodes by seed)."""
    check_out_folder(out, "collection")
    (out / STAGING).mkdir(parents=True, exist_ok=True)
    if (out / MANIFEST).exists():
        manifest = load_manifest(out)
        if manifest.get("config") != cfg.to_dict():
            raise SwmctlError(f"{out} already holds a different collection ({config_difference(manifest['config'], cfg)}); "
                              "use another --out")
    else:
        refuse_foreign_shards(out)  # shards without a manifest are not this run's: never delete them
        manifest = new_manifest(cfg.to_dict())
        save_manifest(out, manifest)
    return manifest, _recover(out, manifest)


def pack_pending(out: Path, manifest: dict[str, Any], pending: list[Path], env_meta: dict[str, Any],
                 episodes_per_shard: int, rest: bool = False) -> None:
    """Pack the staged episodes of ``pending`` (removing them from it), ``episodes_per_shard`` a
    shard: the full shards only, or with ``rest`` every one (a last, smaller shard)."""
    while len(pending) >= episodes_per_shard or (rest and pending):
        _pack(out, manifest, pending[:episodes_per_shard], env_meta)
        del pending[:episodes_per_shard]


def prepare_config(cfg: CollectConfig) -> CollectConfig:
    """The world's checks and defaults, and a trunk's run (base policy or world model) resolved
    to its real path (a missing run is a one-line error before any work, not a crash in a worker)."""
    cfg = get_world(cfg.env).check_config(cfg)
    if cfg.policy_run:
        # loaded once here so that a folder that is not a base policy (or world model) of this
        # world fails in one line now; the workers load their own copies
        load_trunk_proposer(cfg)
        cfg = replace(cfg, policy_run=os.path.realpath(cfg.policy_run),
                      planner_base=None if cfg.planner_base is None else os.path.realpath(cfg.planner_base))
    return cfg


def collect(
    cfg: CollectConfig,
    seeds: list[int],
    out: str | os.PathLike,
    workers: int = 1,
    episodes_per_shard: int = 50,
    on_episode: Callable[[dict[str, Any], CollectReport], None] | None = None,
) -> CollectReport:
    """Collect one episode per seed into ``out``; seeds already there are skipped.

    ``on_episode`` is called after each finished episode (the CLI's progress bar uses it).
    A KeyboardInterrupt stops the workers, keeps every finished episode and returns a report
    with ``interrupted=True``.
    """
    if workers < 1:
        raise SwmctlError(f"--workers must be >= 1, got {workers}")
    if episodes_per_shard < 1:
        raise SwmctlError(f"--episodes-per-shard must be >= 1, got {episodes_per_shard}")
    if not seeds:
        raise SwmctlError("no seeds to collect")
    check_collect_options(cfg)
    cfg = prepare_config(cfg)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SwmctlError(f"--out {out} exists and is not a folder")
    manifest, staged = open_collection(out, cfg)
    env_meta = get_world(cfg.env).env_meta(cfg)

    done = {int(s) for s in manifest["episodes"]} | set(staged)
    todo = [s for s in seeds if s not in done]
    report = CollectReport(out=out, requested=len(seeds), skipped=len(seeds) - len(todo))
    pending: list[Path] = list(staged.values())
    t0 = time.perf_counter()

    def finished(res: dict[str, Any]) -> None:
        report.collected += 1
        report.successes += int(res["success"])
        report.steps += res["steps"]
        report.episode_s += res["total"]
        report.render_s += res["render"]
        report.physics_s += res["physics"]
        report.branches += res.get("branches", 0)
        report.branch_states += res.get("branch_states", 0)
        report.branch_s += res.get("branch_s", 0.0)
        report.seed_success[res["seed"]] = res["success"]
        report.wall_s = time.perf_counter() - t0
        pending.append(staged_episode(out, res["seed"]))
        pack_pending(out, manifest, pending, env_meta, episodes_per_shard)
        if on_episode is not None:
            on_episode(res, report)

    jobs = [(cfg.to_dict(), s, str(out)) for s in todo]
    try:
        if workers == 1 or len(jobs) <= 1:
            for job in jobs:
                finished(_run_one(job))
        else:
            with worker_pool(min(workers, len(jobs)), initializer=_worker_init) as pool:
                for res in pool.imap_unordered(_run_one, jobs):
                    finished(res)
    except KeyboardInterrupt:
        report.interrupted = True
    # Pack what is left so a finished run leaves no staging files. After an interrupt the
    # staged episodes are kept as they are; the next run packs them.
    if not report.interrupted:
        pack_pending(out, manifest, pending, env_meta, episodes_per_shard, rest=True)
    report.wall_s = time.perf_counter() - t0
    return report
