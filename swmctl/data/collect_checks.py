"""Checks of a collection request that do not depend on the world: option ranges, options that do
not apply to the chosen policy, and a folder that is not this command's to write into."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from swmctl.envs.base import PROPOSED_POLICIES, CollectConfig
from swmctl.errors import SwmctlError
from swmctl.utils import validate

NOISY_POLICIES = ("noisy", "mix")  # the policies that take --noise-scale / --random-prob
NOISE_ONLY_POLICIES = PROPOSED_POLICIES  # a proposed trunk with Gaussian action noise: --noise-scale only


# Without --policy, collect what trains a world model best for no task in particular: scripted
# play chains reach and push (LangTable) or pick-and-place (OGBench) subgoals over the whole
# episode, so blocks move in every episode, unlike random actions, and any block may be the
# one that moves, unlike one task's expert.
DEFAULT_POLICY = "play"


def default_collect_out(env: str, policy: str, task: str | None, ood: bool) -> Path:
    """``data/<env>_<policy>[_<task>][_ood]``: the folder ``swmctl collect`` writes without --out."""
    parts = [env, policy] + ([task] if task else []) + (["ood"] if ood else [])
    return Path("data") / "_".join(parts)


def check_collect_options(cfg: CollectConfig) -> None:
    """Numbers in range and no option that the policy would silently ignore."""
    validate.optional(validate.count, "--max-steps", cfg.max_steps)
    validate.optional(validate.number, "--noise-scale", cfg.noise_scale, lo=0)
    validate.optional(validate.fraction, "--random-prob", cfg.random_prob)
    if cfg.policy not in NOISY_POLICIES:
        # 0 is what a world's check_config fills in for these policies (a config it returns
        # must pass again, e.g. when a library user hands it to collect())
        given = [o for o, v in (("--noise-scale", cfg.noise_scale), ("--random-prob", cfg.random_prob))
                 if v is not None and v != 0 and not (o == "--noise-scale" and cfg.policy in NOISE_ONLY_POLICIES)]
        if given:
            raise SwmctlError(f"{' and '.join(given)} appl{'y' if len(given) > 1 else 'ies'} to --policy "
                              f"{' / '.join(NOISY_POLICIES)} only, not {cfg.policy!r}")


def config_difference(old: dict[str, Any], new: CollectConfig) -> str:
    """The fields in which a folder's collection differs from the one asked for, e.g.
    ``policy: folder has 'play', asked 'random'``."""
    want = new.to_dict()
    diffs = [f"{k}: folder has {old.get(k)!r}, asked {want.get(k)!r}"
             for k in sorted(set(old) | set(want)) if old.get(k) != want.get(k)]
    return "; ".join(diffs) or "same settings"


def refuse_foreign_shards(out: Path) -> None:
    """A folder with shards or staged episodes but no manifest was not written by this command (or
    its manifest was removed): resuming would delete those files, so stop instead."""
    found = sorted(p.name for p in out.glob("shard_*.hdf5")) + sorted(p.name for p in out.glob("staging/ep_*.hdf5"))
    if found:
        raise SwmctlError(f"{out} holds {found[0]}{f' and {len(found) - 1} more shard files' if len(found) > 1 else ''} "
                          "but no manifest.json; refusing to touch them: use another --out")


def check_collect_request(cfg: CollectConfig, out: Path) -> CollectConfig:
    """Everything about a collection checked before the first episode: options, the world's own
    checks and the output folder. Returns the config with the world's defaults filled in."""
    from swmctl.utils.outdirs import check_out_folder

    from swmctl.data.manifest import load_manifest

    from swmctl.data.collect import prepare_config  # here: collect imports this module

    check_collect_options(cfg)
    cfg = prepare_config(cfg)
    check_out_folder(out, "collection")
    if (Path(out) / "manifest.json").is_file():
        old = load_manifest(out)["config"]
        if old != cfg.to_dict():
            raise SwmctlError(f"{out} already holds a different collection ({config_difference(old, cfg)}); "
                              "use another --out")
    elif Path(out).is_dir():
        refuse_foreign_shards(Path(out))
    return cfg
