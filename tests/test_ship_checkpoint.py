"""scripts/ship_checkpoint.py: the model card's closed-loop lines say what agent was measured."""

from __future__ import annotations

import json
from pathlib import Path

from repo_scripts import load_repo_script


def _eval_folder(tmp: Path, **config) -> Path:
    cfg = {"task": "stack_blue_yellow", "ood": False, "planner": "select", "policy": "BASE", "proposals": 16,
           "seeds": [6000, 6049], "objective": None, **config}
    info = {"config": cfg, "aggregated": {"successes": 16, "episodes": 50, "pc_success": 32.0, "ci95": [20.8, 45.8]}}
    (tmp / "eval_info.json").write_text(json.dumps(info))
    return tmp


def test_success_line_names_a_completion_threshold_only_when_one_was_set(tmp_path):
    ship = load_repo_script("scripts/ship_checkpoint.py")
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    with_threshold = ship.success_line(_eval_folder(a, done_threshold=0.7))
    without = ship.success_line(_eval_folder(b))
    assert "subgoal done above 0.7" in with_threshold and "best of 16 proposals" in with_threshold
    assert "subgoal done above" not in without
    assert "16/50 = 32% [21, 46]" in without and "seeds 6000-6049" in without
