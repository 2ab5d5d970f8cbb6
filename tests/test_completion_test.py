"""benchmarks/completion_test.py: the completion test's outcomes on known traces, and a run on the
oracle's episodes with a tiny model (the truth follows the env's own success test)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from repo_scripts import load_repo_script

from swmctl.envs.langtable.tasks import parse_task
from swmctl.model.actions import ActionStats
from swmctl.model.swm import SemanticWorldModel
from swmctl.planning.spec import Subgoal, Term, load_task_spec, spec_questions

CT = load_repo_script("benchmarks/completion_test.py")
MS1 = CT.MULTISTEP_TASKS[0]


def trace(scores, gaps, steps=None):  # noqa: ANN001
    t = CT.SubgoalTrace(MS1, 0, 0)
    t.steps, t.scores, t.gaps = list(steps or range(0, 4 * len(scores), 4)), list(scores), list(gaps)
    t.truth = [g < 0 for g in gaps]
    return t


def test_done_score_is_the_least_desired_p_over_the_done_terms():
    g = Subgoal("g", (Term("a?", True, 0.5, done=True), Term("b?", False, 0.3, done=True), Term("c?", True, 0.2)))
    p_yes = np.array([0.95, 0.2, 0.01])  # p(desired): 0.95, 0.8, (0.01 is not a done term)
    assert g.done_score(p_yes) == pytest.approx(0.8)
    assert g.is_done(p_yes) is False  # 0.8 < 0.9
    assert Subgoal("g", g.terms, done_threshold=0.7).is_done(p_yes) is True


def test_episode_outcomes_on_known_traces():
    on_time = trace([0.0, 0.2, 0.6, 0.95], [0.10, -0.01, -0.02, -0.03])  # done from step 4, passes 0.5 at 8
    assert CT.episode_outcome(on_time, 0.5) == ("on_time", 4)
    assert CT.episode_outcome(on_time, 0.1) == ("on_time", 0)
    assert CT.episode_outcome(on_time, 0.99) == ("missed", None)
    early = trace([0.7, 0.2, 0.9], [0.05, -0.01, -0.02])  # passes 0.5 before the push is done
    assert CT.episode_outcome(early, 0.5) == ("premature", None)
    assert CT.episode_outcome(early, 0.8) == ("on_time", 4)
    assert CT.episode_outcome(trace([0.1, 0.2], [0.1, 0.1]), 0.5) == ("never_done", None)


def test_summary_counts_rates_and_best_threshold():
    traces = [trace([0.0, 0.2, 0.6, 0.95], [0.10, -0.01, -0.02, -0.03]),
              trace([0.7, 0.2, 0.9], [0.05, -0.01, -0.02])]
    s = CT.summarise(traces, [0.5, 0.8])
    assert (s["episodes"], s["frames"], s["done_frames"]) == (2, 7, 5)
    # done scores 0.2, 0.6, 0.95, 0.2, 0.9 against not-done 0.0, 0.7: 7 of 10 pairs ordered right
    assert s["auc"] == pytest.approx(0.7)
    t5, t8 = s["thresholds"]["0.5"], s["thresholds"]["0.8"]
    assert t5["true_positive_rate"] == pytest.approx(3 / 5) and t5["false_positive_rate"] == pytest.approx(1 / 2)
    assert (t5["on_time"], t5["premature"]) == (1, 1) and (t8["on_time"], t8["premature"]) == (2, 0)
    assert s["best_threshold"] == 0.8
    assert [b["frames"] for b in s["by_gap"].values()] == [1, 4, 0, 2]  # bins hold [lo, hi)
    assert s["by_gap"]["done, gap < -2.5 cm"]["median_score"] == pytest.approx(0.95)
    assert CT.ranking_auc(np.array([0.1, 0.2]), np.array([True, True])) is None


def test_bad_options_are_one_line(tmp_path, capsys):
    for argv, msg in ((["--thresholds", "0.5,2"], "--thresholds"), (["--every", "0"], "--every"),
                      (["--tasks", "push_red_moon_to_blue_cube"], "one subgoal"),
                      (["--world", "ogbench", "--tasks", "reach_red"], "one subgoal"),
                      (["--world", "ogbench", "--tasks", "stack_red_red"], "stack_red_red"),
                      (["--ood"], "--tasks")):
        assert CT.main(["--model", str(tmp_path), *argv]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1


def test_run_on_the_oracle_with_a_tiny_model(tmp_path, capsys):
    torch.manual_seed(0)
    qs = sorted(set(spec_questions(load_task_spec("langtable", MS1))))
    m = SemanticWorldModel.build(qs, ActionStats.from_bounds(-0.03, 0.03, dim=2), "langtable", (180, 320),
                                 image_size=(90, 160), max_actions=16, d_model=32, conv_channels=32, head_hidden=64)
    m.save(tmp_path / "m", {"note": "untrained, for tests"})
    assert CT.main(["--model", str(tmp_path / "m"), "--tasks", MS1, "--seeds", "100", "--max-steps", "12",
                    "--every", "4", "--thresholds", "0.5", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    a = report["all"]
    assert a["episodes"] == 1 and a["frames"] == 4  # steps 0, 4, 8 and the last frame (12)
    # the truth is the env's own test: the oracle does not finish the first push in 12 steps
    traces = CT.trace_episode(SemanticWorldModel.load(tmp_path / "m"), MS1, 100, 4, 12)
    assert len(traces) == len(parse_task(MS1).subgoals) - 1 == 1
    assert traces[0].steps == [0, 4, 8, 12] and all(0 <= s <= 1 for s in traces[0].scores)
    assert a["done_frames"] == sum(traces[0].truth) and traces[0].gaps[0] > 0


def test_ogbench_truth_is_the_envs_grasp_progress_on_the_expert(tmp_path, capsys):
    """OGBench: the expert of seed 9100 grasps at step 10 (and stacks at 25); the traced truth of
    the grasp subgoal is the env's own privileged progress at the traced frames."""
    pytest.importorskip("ogbench")
    torch.manual_seed(0)
    task = "stack_blue_yellow"
    qs = sorted(set(spec_questions(load_task_spec("ogbench", task))))
    m = SemanticWorldModel.build(qs, ActionStats.from_bounds(-1, 1, dim=5), "ogbench", (224, 224),
                                 image_size=(112, 112), max_actions=16, d_model=32, conv_channels=32, head_hidden=64)
    m.save(tmp_path / "m", {"note": "untrained, for tests"})
    traces = CT.trace_episode(SemanticWorldModel.load(tmp_path / "m"), task, 9100, 4, 20, "ogbench", ood=True)
    assert len(traces) == 1 and traces[0].steps == [0, 4, 8, 12, 16, 20]
    assert traces[0].truth == [False, False, False, True, True, True] and not traces[0].gaps
    assert CT.main(["--model", str(tmp_path / "m"), "--world", "ogbench", "--tasks", task, "--seeds", "9100",
                    "--max-steps", "20", "--thresholds", "0.5", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["world"] == "ogbench" and report["all"]["done_frames"] == 3 and "by_gap" not in report["all"]
    assert CT.main(["--model", str(tmp_path / "m"), "--world", "langtable", "--seeds", "100"]) == 2
    assert "ogbench model" in capsys.readouterr().err
