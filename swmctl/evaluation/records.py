"""The loader of an evaluation's per-episode records (``episodes/seed_<s>.json``) on resume."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from swmctl.data.manifest import read_json
from swmctl.errors import SwmctlError

# field -> (accepted types, description); what summarize() and the tables read
FIELDS: dict[str, tuple[tuple[type, ...], str]] = {
    "seed": ((int,), "an integer"),
    "success": ((bool,), "true or false"),
    "steps": ((int,), "an integer"),
    "plans": ((int,), "an integer"),
    "plan_s": ((int, float), "a number"),
    "wall_s": ((int, float), "a number"),
}
# fields that records written before they existed lack; when present, checked like the others
OPTIONAL_FIELDS: dict[str, tuple[tuple[type, ...], str]] = {
    "decisions": ((int,), "an integer"),
    "act_s": ((int, float), "a number"),
}
# a multi-step episode's step and subgoal lists (evaluation.runner.subgoal_summary reads them)
STEP_LISTS = ("subgoal_switch_steps", "true_subgoal_at_switch", "true_subgoal_done_steps")


def objective_label(config: dict[str, Any]) -> str:
    """The planning value an evaluation's ``eval_config.json`` used, in words: written before the
    field existed means "prob"; null means each subgoal's spec."""
    return config.get("objective", "prob") or "per subgoal spec"


def load_episode_record(path: Path) -> dict[str, Any]:
    rec = read_json(path, "episode record")
    hint = "; delete it to run that episode again"
    if not isinstance(rec, dict):
        raise SwmctlError(f"{path} must be a JSON object{hint}")
    for k, (types, desc) in [*FIELDS.items(), *((k, t) for k, t in OPTIONAL_FIELDS.items() if k in rec)]:
        v = rec.get(k)
        if k not in rec or not isinstance(v, types) or (isinstance(v, bool) and bool not in types):
            raise SwmctlError(f"{path}: field {k!r} must be {desc}, got {v!r}{hint}")
        if k != "success" and v < 0:
            raise SwmctlError(f"{path}: field {k!r} must be >= 0, got {v!r}{hint}")
    to_go = rec.get("to_go_m")
    if to_go is not None and not (isinstance(to_go, dict) and all(
            isinstance(to_go.get(k), (int, float)) and not isinstance(to_go.get(k), bool) and to_go[k] >= 0
            for k in ("start", "best", "final"))):
        raise SwmctlError(f"{path}: field 'to_go_m' must hold start, best and final distances >= 0, got {to_go!r}{hint}")
    for k in STEP_LISTS:
        v = rec.get(k, [])
        if not (isinstance(v, list) and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v)):
            raise SwmctlError(f"{path}: field {k!r} must be a list of integers >= 0, got {v!r}{hint}")
    if path.name != f"seed_{rec['seed']}.json":
        raise SwmctlError(f"{path}: field 'seed' is {rec['seed']}, not the seed of its file name{hint}")
    return rec


def load_episode_records(folder: Path) -> dict[int, dict[str, Any]]:
    """seed -> record of every ``seed_*.json`` in ``folder`` (an evaluation's ``episodes/``); a
    malformed one stops with one line (it is never deleted: the user decides whether to remove it
    and run that episode again). A missing folder has none."""
    done = {}
    if folder.is_dir():
        for p in sorted(folder.glob("seed_*.json")):
            rec = load_episode_record(p)
            done[rec["seed"]] = rec
    return done
