"""Task specs: the shipped YAML files load for every task family; bad files give one-line errors."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from swmctl.data.saqa.templates import get_templates
from swmctl.errors import SwmctlError
from swmctl.planning.spec import load_task_spec, tasks_dir


def test_shipped_specs_match_the_paper():
    push = load_task_spec("langtable", "push_red_moon_to_blue_cube")
    (g,) = push.subgoals
    assert g.questions == ["Is the red moon touching the blue cube?",
                           "Are the red moon and the blue cube closer together?"]
    assert list(g.weights) == pytest.approx([0.8, 0.2]) and list(g.desired) == [True, True]
    sep = load_task_spec("langtable", "separate_green_star_from_red_moon_and_blue_cube")
    (g,) = sep.subgoals
    assert g.questions[0] == "Is the robotic peg touching the green star?"
    assert list(g.weights) == pytest.approx([0.6, 0.2, 0.2])  # 0.4 split across the avoid blocks
    assert list(g.desired) == [True, False, False]
    stack = load_task_spec("ogbench", "stack_blue_yellow")
    assert [s.questions for s in stack.subgoals] == [
        ["Is the robot grasping the blue cube?"],
        ["Is the blue cube on top of the yellow cube?", "Is the robot grasping the blue cube?"]]
    reach = load_task_spec("ogbench", "reach_red")
    assert reach.subgoals[0].questions[0] == "Is the robotic gripper touching the red cube?"
    multi = load_task_spec("langtable", "push_red_pentagon_to_blue_moon_then_yellow_pentagon_to_red_moon")
    assert [s.name for s in multi.subgoals] == ["push the red pentagon to the blue moon",
                                               "push the yellow pentagon to the red moon"]


def test_spec_questions_are_training_wordings():
    wordings = {w: {t.text for t in tpls} for w, tpls in get_templates().items()}
    all_text = {t for ts in wordings.values() for t in ts}
    spec = load_task_spec("langtable", "reach_blue_cube")
    # the canonical template of the family, filled in
    assert "Is the robotic peg touching the {target}?" in all_text
    assert spec.subgoals[0].questions[0] == "Is the robotic peg touching the blue cube?"


def test_separate_with_avoid_blocks_drawn_at_reset_needs_the_reset_info():
    with pytest.raises(SwmctlError, match="draws its avoid blocks at reset"):
        load_task_spec("langtable", "separate_green_star")
    info = {"task": {"subgoals": [{"kind": "separate", "block": "green_star", "avoid": ["red_moon"]}]}}
    spec = load_task_spec("langtable", "separate_green_star", info)
    assert spec.subgoals[0].questions[1] == "Is the red moon touching the green star?"


def test_completion_test_reads_zero_horizon_probabilities():
    g = load_task_spec("langtable", "separate_green_star_from_red_moon_and_blue_cube").subgoals[0]
    assert g.is_done(np.array([0.0, 0.05, 0.02]))  # both avoid blocks "no" with p > 0.9
    assert not g.is_done(np.array([1.0, 0.05, 0.5]))


def _copy_specs(tmp_path: Path) -> Path:
    root = tmp_path / "tasks"
    shutil.copytree(tasks_dir(), root)
    return root


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace("weight: 0.8", "weight: 0"), "weight must be a positive number"),
    (lambda s: s.replace("weight: 0.8", "weight: -1"), "weight must be a positive number"),
    (lambda s: s.replace("slots: {a: a, b: b}\n        answer: yes\n        weight: 0.8",
                         "slots: {a: a, b: c}\n        answer: yes\n        weight: 0.8"), "unknown slot 'c'"),
    (lambda s: s.replace("answer: yes\n        weight: 0.8", "answer: maybe\n        weight: 0.8"), "yes or no"),
    (lambda s: s.replace("family: block_touching_block", "family: block_flying"), "unknown"),
    (lambda s: s.replace("family: block_touching_block", "family: cube_on_cube"), "belongs to ogbench"),
    (lambda s: s.replace("        done: true\n", ""), "no question is marked done"),
    (lambda s: s.replace("done_threshold: 0.9", "done_threshold: 1.5"), "done_threshold"),
    (lambda s: s[:s.index("    questions:")] + "    questions: []\n", "non-empty list"),
    (lambda s: s[:s.index("subgoals:")] + "subgoals: []\n", "non-empty list"),
    (lambda s: s.replace("subgoals:", "subgoals: [\n"), "malformed YAML"),
    (lambda s: s.replace("slots: [a, b]", "slots: [a, b]\ncolour: red"), "unknown key"),
    (lambda s: s.replace("done_threshold: 0.9", "done_threshold: 0.9\n    objective: max"), "objective must be one of"),
    (lambda s: s.replace("done_threshold: 0.9", "done_threshold: 0.9\n    undo_threshold: 0.95"),
     "undo_threshold must be below the completion threshold 0.9"),
    (lambda s: s.replace("done_threshold: 0.9", "done_threshold: 0.9\n    undo_threshold: lots"), "undo_threshold must be in"),
])
def test_bad_spec_files_are_one_line_errors(tmp_path, edit, message):
    root = _copy_specs(tmp_path)
    path = root / "langtable" / "push.yaml"
    path.write_text(edit(path.read_text()))
    with pytest.raises(SwmctlError, match=message) as e:
        load_task_spec("langtable", "push_red_moon_to_blue_cube", directory=root)
    assert "\n" not in str(e.value)


def test_text_questions_with_placeholders(tmp_path):
    root = _copy_specs(tmp_path)
    (root / "langtable" / "reach.yaml").write_text(
        "world: langtable\nslots: [target]\nsubgoals:\n  - name: near {target}\n    questions:\n"
        "      - text: Is the peg near the {target}?\n        answer: yes\n        weight: 2\n        done: true\n")
    spec = load_task_spec("langtable", "reach_red_moon", directory=root)
    assert spec.subgoals[0].questions == ["Is the peg near the red moon?"]
    assert spec.subgoals[0].name == "near red moon"
    (root / "langtable" / "reach.yaml").write_text(
        "world: langtable\nslots: [target]\nsubgoals:\n  - questions:\n"
        "      - text: Is the peg near the {goal}?\n        answer: yes\n        weight: 1\n        done: true\n")
    with pytest.raises(SwmctlError, match="unknown slot"):
        load_task_spec("langtable", "reach_red_moon", directory=root)


def test_unknown_tasks_and_missing_files(tmp_path):
    with pytest.raises(SwmctlError):
        load_task_spec("langtable", "fly_red_moon")
    with pytest.raises(SwmctlError, match="missing"):
        load_task_spec("langtable", "reach_red_moon", directory=tmp_path)


def test_subgoal_objective_comes_from_the_spec_unless_the_command_line_says():
    from swmctl.planning.value import objective_for

    grasp, place = load_task_spec("ogbench", "stack_blue_yellow").subgoals
    assert grasp.objective is None and place.objective == "prob"  # measured: docs/planning.md
    assert objective_for(grasp, None) == "logprob" and objective_for(place, None) == "prob"
    assert objective_for(place, "logprob") == "logprob"  # --objective applies to every subgoal
    reach = load_task_spec("langtable", "reach_blue_cube").subgoals[0]
    assert objective_for(reach, None) == "logprob"



def test_a_spec_file_may_send_the_agent_back_to_a_subgoal(tmp_path):
    root = _copy_specs(tmp_path)
    path = root / "ogbench" / "stack.yaml"
    text = path.read_text()
    path.write_text(text.replace("done_threshold: 0.9", "done_threshold: 0.9\n    undo_threshold: 0.2", 1))
    spec = load_task_spec("ogbench", "stack_blue_yellow", directory=root)
    assert [g.undo_threshold for g in spec.subgoals] == [0.2, None]
    assert spec.with_undo_threshold(0.3).subgoals[0].undo_threshold == 0.3  # the command line wins
