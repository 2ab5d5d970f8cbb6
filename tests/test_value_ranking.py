"""benchmarks/value_ranking.py on OGBench stacking: the report, distinct candidates, the stacking gain."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from repo_scripts import load_repo_script

BLUE, YELLOW = 1, 2  # stack_blue_yellow: cube a, cube b


# the name benchmarks/push_terms.py finds it under, so that both use this one module
VR = load_repo_script("benchmarks/value_ranking.py", "value_ranking_benchmark")


def _state(gripper, cubes, grasped=(), touching=()) -> dict[str, np.ndarray]:  # noqa: ANN001
    """A hand-made privileged state: cube centres as {index: xyz}, others on the floor far away."""
    pos = np.array([[0.3 + 0.1 * i, -0.2, 0.02] for i in range(4)])
    for i, xyz in cubes.items():
        pos[i] = xyz
    g = np.zeros(4, bool)
    g[list(grasped)] = True
    t = np.zeros((4, 4), bool)
    for i, j in touching:
        t[i, j] = t[j, i] = True
    return {"gripper_pos": np.asarray(gripper, np.float32), "cube_pos": pos.astype(np.float32),
            "grasped": g, "cube_touching": t}


def _chunk(*states: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: np.stack([s[k] for s in states]) for k in states[0]}


def _gain(phase: int, *states: dict[str, np.ndarray]) -> float:
    return float(VR.stack_gain([_chunk(*states)], BLUE, YELLOW, phase)[0])


def test_stack_gain_on_hand_made_states() -> None:
    bonus = VR.STACK_BONUS_M
    far, near = _state((0.4, 0.0, 0.25), {BLUE: (0.4, 0.0, 0.02)}), _state((0.4, 0.0, 0.07), {BLUE: (0.4, 0.0, 0.02)})
    held = _state((0.4, 0.0, 0.02), {BLUE: (0.4, 0.0, 0.02)}, grasped=[BLUE])
    assert _gain(0, far, near) == pytest.approx(0.18, abs=1e-6)  # grasp: the pinch came 18 cm closer
    assert _gain(0, far, held) == pytest.approx(0.23 + bonus, abs=1e-6)  # ... and closed on the cube
    assert _gain(0, near, far) == pytest.approx(-0.18, abs=1e-6)

    def carried(x: float, z: float, grasped: bool = True) -> dict[str, np.ndarray]:
        return _state((x, 0.0, z), {BLUE: (x, 0.0, z), YELLOW: (0.6, 0.0, 0.02)}, grasped=[BLUE] if grasped else [])

    on_b = _state((0.6, 0.0, 0.15), {BLUE: (0.6, 0.0, 0.06), YELLOW: (0.6, 0.0, 0.02)}, touching=[(BLUE, YELLOW)])
    assert _gain(1, carried(0.4, 0.02), carried(0.4, 0.3)) == pytest.approx(0.0, abs=1e-6)  # lifting is no regress
    assert _gain(1, carried(0.4, 0.3), carried(0.5, 0.3)) == pytest.approx(0.1, abs=1e-6)  # carried 10 cm nearer
    assert _gain(1, carried(0.4, 0.3), carried(0.5, 0.02, grasped=False)) == pytest.approx(0.1 - bonus, abs=1e-6)
    assert _gain(1, carried(0.4, 0.3), on_b) == pytest.approx(0.2 + bonus, abs=1e-6)  # placed and released
    # The subgoal a state is in: grasp until cube a is held, place while it is held or rests on b.
    assert [VR.stack_phase(s, BLUE, YELLOW) for s in (far, held, on_b, carried(0.4, 0.02, False))] == [0, 1, 1, 0]


def test_ogbench_ranking_report_and_distinct_candidates() -> None:
    pytest.importorskip("ogbench")
    from swmctl.model.actions import ActionStats
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.planning.spec import load_task_spec, spec_questions

    task = "stack_blue_yellow"
    torch.manual_seed(0)
    qs = list(spec_questions(load_task_spec("ogbench", task)))
    model = SemanticWorldModel.build(qs, ActionStats.from_bounds(-1, 1, dim=5), "ogbench", (224, 224),
                                     image_size=(112, 112), max_actions=16, d_model=32, conv_channels=32,
                                     head_hidden=64)
    args = VR.build_parser().parse_args(["--model", "unused", "--world", "ogbench", "--tasks", task,
                                         "--proposer", "oracle_noise", "--seeds", "6000", "--candidates", "3",
                                         "--replans", "1", "--execute", "1", "--skip", "0"])
    assert VR.check_args(args) == (task,)
    tally = VR.collect(model, "ogbench", task, [6000], args)
    assert tally.phases == [0] and tally.values[0].shape == tally.gains[0].shape == (3,)
    assert np.ptp(tally.gains[0]) > 1e-3  # the oracle and its noisy copies really are different rollouts
    report = VR.summarize(tally, task, args)
    assert {"task", "proposer", "replans", "candidates", "corr_value_true_gain", "value_pick_beats_average",
            "true_gain_of_value_pick_m", "true_gain_of_average_m", "seconds"} <= set(report)
    assert report["replans"] == 1 and report["candidates"] == 3 and "skip" not in report
    assert [g["replans"] for g in report["per_subgoal"]] == [1, 0]
    assert report["per_subgoal"][0]["subgoal"] == "grasp the blue cube"
    # One question at this replan ("grasped"), answered for 3 candidates x 2 prefixes.
    assert 0.0 <= report["cube_grasped_accuracy"] <= 1.0 and "cube_on_cube_accuracy" not in report
    assert len(tally.answers["cube_grasped"][0]) == 6


def test_ranking_summary_on_known_numbers() -> None:
    # Replan 1: V orders the candidates exactly like their gains; replan 2: exactly backwards.
    values = [np.array([0.0, 1.0, 2.0]), np.array([2.0, 1.0, 0.0])]
    gains = [np.array([0.01, 0.02, 0.03]), np.array([0.0, 0.0, 0.06])]
    out = VR.ranking_summary(values, gains)
    assert out["corr_value_true_gain"] == pytest.approx((1.0 + np.corrcoef([2, 1, 0], [0, 0, 0.06])[0, 1]) / 2)
    assert out["value_pick_beats_average"] == pytest.approx(0.5)  # 0.03 > 0.02; 0.0 < 0.02
    assert out["true_gain_of_value_pick_m"] == pytest.approx((0.03 + 0.0) / 2)
    assert out["true_gain_of_average_m"] == pytest.approx((0.02 + 0.02) / 2)
    assert out["true_gain_of_best_m"] == pytest.approx((0.03 + 0.06) / 2)  # what a perfect ranker would pick
    assert out["true_gain_spread_m"] == pytest.approx((np.std([0.01, 0.02, 0.03]) + np.std([0, 0, 0.06])) / 2)
    assert VR.ranking_summary([], [])["true_gain_of_best_m"] is None


def test_oracle_value_and_within_replan_auc_on_known_numbers() -> None:
    """V* is the spec's value with true answers; corr(V, V*) measures the model against its own
    spec, corr(V*, gain) the spec against the gain; the AUC pools (yes, no) pairs of one replan."""
    from swmctl.planning.spec import Subgoal, Term

    goal = Subgoal("g", (Term("touching?", True, 0.8, True), Term("apart?", False, 0.2, False)), 0.9)
    truth = np.array([[[True, False], [True, False]],     # both desired after both prefixes: 2 x (0.8 + 0.2)
                      [[False, False], [True, True]],     # 0.2 + 0.8
                      [[False, True], [False, True]]])    # nothing desired
    assert VR.oracle_value(goal, truth) == pytest.approx([2.0, 1.0, 0.0])
    # replan 1: the yes candidate above both no's (2 wins); replan 2: a tie and a loss; replan 3: all no
    pairs = [(np.array([0.9, 0.1, 0.2]), np.array([True, False, False])),
             (np.array([0.3, 0.3, 0.5]), np.array([True, False, False])),
             (np.array([0.3, 0.4]), np.array([False, False]))]
    auc = VR.within_replan_auc(pairs)
    assert auc == {"auc": pytest.approx((2 + 0.5 + 0) / 4), "mixed_replans": 2, "pairs": 4}
    assert VR.within_replan_auc(pairs[2:])["auc"] is None
    values = [np.array([0.0, 1.0, 2.0]), np.array([1.0, 2.0, 3.0])]
    gains = [np.array([0.03, 0.02, 0.01]), np.array([0.0, 0.01, 0.02])]
    oracle = [np.array([2.0, 2.0, 0.0]), np.array([1.0, 1.0, 1.0])]  # the second replan's V* is flat
    out = VR.ranking_summary(values, gains, oracle)
    assert out["oracle_value_varies"] == pytest.approx(0.5)
    assert out["corr_value_oracle_value"] == pytest.approx(np.corrcoef([0, 1, 2], [2, 2, 0])[0, 1])
    assert out["corr_oracle_value_true_gain"] == pytest.approx(np.corrcoef([2, 2, 0], [0.03, 0.02, 0.01])[0, 1])
    # V*'s pick: the tied best of replan 1 share (0.03 + 0.02) / 2; replan 2 all tie: the mean 0.01
    assert out["true_gain_of_oracle_pick_m"] == pytest.approx((0.025 + 0.01) / 2)
    # how often the perfect model's pick beats the average, ties broken uniformly: replan 1, of the
    # tied best (0.03, 0.02) only 0.03 is above the average 0.02: 1/2; replan 2 (flat), 1 of 3 is
    assert out["oracle_pick_beats_average"] == pytest.approx((0.5 + 1 / 3) / 2)
    assert out["corr_value_true_gain_where_oracle_varies"] == pytest.approx(-1.0)  # V is backwards in replan 1
    assert out["corr_value_true_gain_where_oracle_flat"] == pytest.approx(1.0)
    assert "corr_value_oracle_value" not in VR.ranking_summary(values, gains)


def test_follow_pick_runs_the_episode_on_the_values_pick_and_reports_step_windows() -> None:
    """--follow pick: the trunk executes V's pick, so a value that prefers the candidate pushing
    hardest drives the trunk differently from the proposer's own chunk; by_step splits the replans."""
    task = "push_red_moon_to_blue_cube"
    base = ["--model", "unused", "--tasks", task, "--proposer", "oracle_noise", "--candidates", "3", "--replans", "3",
            "--execute", "4", "--step-windows", "0,8"]

    class Fake:  # V = how far the chunk moves the peg to +x: the pick is the most rightward chunk
        def __init__(self, *a, **k) -> None:  # noqa: ANN002, ANN003
            self.prefixes = [8, 16]

        def desired_probs(self, a: torch.Tensor) -> torch.Tensor:
            return torch.full((a.shape[0], 2, 2), 0.5)

        def __call__(self, a: torch.Tensor) -> torch.Tensor:
            return a[..., 0].sum(-1)

    orig = VR.ValueFunction
    VR.ValueFunction = Fake
    try:
        runs = {}
        for follow in ("proposal", "pick"):
            args = VR.build_parser().parse_args([*base, "--follow", follow])
            VR.check_args(args)
            tally = VR.collect(None, "langtable", task, [6000], args)
            runs[follow] = tally
            report = VR.summarize(tally, task, args)
            assert tally.steps == [0, 4, 8]
            assert [w["steps"] for w in report["by_step"]] == ["0-7", "8-"]
            assert [w["replans"] for w in report["by_step"]] == [2, 1]
            assert ("follow" in report) == (follow == "pick")
    finally:
        VR.ValueFunction = orig
    # the same first replan (same start), then different trunks
    assert np.array_equal(runs["proposal"].gains[0], runs["pick"].gains[0])
    assert not np.array_equal(runs["proposal"].gains[2], runs["pick"].gains[2])
    with pytest.raises(SystemExit):
        VR.build_parser().parse_args([*base[:-2], "--step-windows", "4,2"])


def test_push_terms_report_on_a_langtable_episode() -> None:
    """benchmarks/push_terms.py: every term's correlation and the 'moved' diagnostics, on one replan."""
    from swmctl.model.actions import ActionStats
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.planning.spec import load_task_spec, spec_questions

    PT = load_repo_script("benchmarks/push_terms.py")
    task = "push_red_moon_to_blue_cube"
    torch.manual_seed(0)
    model = SemanticWorldModel.build(list(spec_questions(load_task_spec("langtable", task))),
                                     ActionStats.from_bounds(-0.03, 0.03, dim=2), "langtable", (180, 320),
                                     image_size=(90, 160), max_actions=16, d_model=32, conv_channels=32, head_hidden=64)
    args = VR.build_parser().parse_args(["--model", "unused", "--tasks", task, "--proposer", "oracle_noise",
                                         "--candidates", "4", "--replans", "2", "--execute", "4"])
    VR.check_args(args)
    report = PT.measure(model, task, [6000], args)
    assert report["replans"] == 2 and report["task"] == task
    assert len(report["corr_log_p_desired_gain"]) == 2 * 2  # 2 questions x prefixes 8 and 16
    assert all(c is None or -1.0 <= c <= 1.0 for c in report["corr_log_p_desired_gain"].values())
    assert 0.0 <= report["share_moving_a"] <= 1.0
    assert PT.mean_corr([np.array([1.0, 2, 3])], [np.array([2.0, 4, 7])]) == pytest.approx(
        np.corrcoef([1, 2, 3], [2, 4, 7])[0, 1])
    assert PT.mean_corr([np.ones(3)], [np.arange(3.0)]) is None  # a constant side: no correlation


def test_avd_ranks_by_the_world_model_on_predicted_frames(tmp_path) -> None:
    """--avd: the ranked V is the AVD planner's (the SWM at zero horizon on AVD's frames), recomputed
    here on the same candidates and frame; without it V is the SWM's own; a wrong AVD is one error."""
    from swmctl.avd.config import AVDConfig
    from swmctl.avd.model import AVDModel
    from swmctl.errors import SwmctlError
    from swmctl.model.actions import ActionStats
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.planning.avd import AVDValue
    from swmctl.planning.spec import load_task_spec, spec_questions

    task = "push_red_moon_to_blue_cube"
    torch.manual_seed(0)
    model = SemanticWorldModel.build(list(spec_questions(load_task_spec("langtable", task))),
                                     ActionStats.from_bounds(-0.03, 0.03, dim=2), "langtable", (180, 320),
                                     image_size=(90, 160), max_actions=16, d_model=32, conv_channels=32, head_hidden=64)
    tiny = {"channels": [8, 8, 16], "blocks": 1, "groups": 4, "embed_dim": 16, "num_inference_steps": 2}
    AVDModel.build(AVDConfig.from_dict({**AVDConfig().to_dict(), **tiny})).save(tmp_path / "avd")
    base = ["--model", "unused", "--tasks", task, "--proposer", "oracle_noise", "--candidates", "3",
            "--replans", "1", "--execute", "4"]
    seen = {}
    orig = VR.AVDValue

    class Recording(AVDValue):  # the benchmark's AVDValue, keeping what it was called on
        def __call__(self, actions: torch.Tensor) -> torch.Tensor:
            seen.update(image=self.image.copy(), actions=actions.clone(), seed=self.seed, subgoal=self.subgoal)
            return super().__call__(actions)

    VR.AVDValue = Recording
    try:
        runs = {}
        for extra in ([], ["--avd", str(tmp_path / "avd")]):
            args = VR.build_parser().parse_args([*base, *extra])
            VR.check_args(args)
            runs[bool(extra)] = VR.collect(model, "langtable", task, [6000], args)
    finally:
        VR.AVDValue = orig
    avd = AVDModel.load(tmp_path / "avd")
    again = AVDValue(avd, model, seen["image"], seen["subgoal"], 16, seen["seed"])(seen["actions"]).numpy()
    np.testing.assert_allclose(runs[True].values[0], again, rtol=1e-5, atol=1e-6)
    assert not np.allclose(runs[True].values[0], runs[False].values[0])
    np.testing.assert_array_equal(runs[True].gains[0], runs[False].gains[0])  # the same candidates and outcomes
    AVDModel.build(AVDConfig.from_dict({**AVDConfig().to_dict(), **tiny, "chunk": 8})).save(tmp_path / "avd8")
    with pytest.raises(SwmctlError, match="after 8 actions"):
        VR.load_avd(VR.build_parser().parse_args([*base, "--avd", str(tmp_path / "avd8")]), "langtable")
