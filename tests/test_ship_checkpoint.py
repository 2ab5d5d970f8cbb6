"""scripts/ship_checkpoint.py: the model card's closed-loop lines say what agent was measured."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "ship_checkpoint.py"


def _ship():
    spec = importlib.util.spec_from_file_location("ship_checkpoint", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _eval_folder(tmp: Path, **config) -> Path:
    cfg = {"task": "stack_blue_yellow", "ood": False, "planner": "select", "policy": "BASE", "proposals": 16,
           "seeds": [6000, 6049], "objective": None, **config}
    info = {"config": cfg, "aggregated": {"successes": 16, "episodes": 50, "pc_success": 32.0, "ci95": [20.8, 45.8]}}
    (tmp / "eval_info.json").write_text(json.dumps(info))
    return tmp


def test_success_line_names_a_completion_threshold_only_when_one_was_set(tmp_path):
    ship = _ship()
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    with_threshold = ship.success_line(_eval_folder(a, done_threshold=0.7))
    without = ship.success_line(_eval_folder(b))
    assert "subgoal done above 0.7" in with_threshold and "best of 16 proposals" in with_threshold
    assert "subgoal done above" not in without
    assert "16/50 = 32% [21, 46]" in without and "seeds 6000-6049" in without
