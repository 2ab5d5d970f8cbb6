"""Planning: the value V^{T,c}, MPPI and gradient planners, the closed-loop agent, on a stub world
model whose probabilities are known in closed form."""

import numpy as np
import pytest
import torch

from swmctl.errors import SwmctlError
from swmctl.model.actions import ActionStats
from swmctl.planning import ValueFunction, get_planner, planner_names
from swmctl.planning.agent import PlanningAgent
from swmctl.planning.spec import Subgoal, TaskSpec, Term
from swmctl.planning.value import prefix_lengths

RIGHT = "Did the robotic peg move to the right?"
LEFT = "Did the robotic peg move to the left?"
DONE = "Is the first job done?"


class StubModel:
    """p(yes | RIGHT) = sigmoid(k * mean dx over the prefix / limit); LEFT is its opposite.

    DONE answers (at zero horizon) whatever ``done_now`` says. So the value is known exactly and
    rises with rightward actions; the best plan pushes every dx to the upper bound.
    """

    def __init__(self, k: float = 4.0):
        self.action_stats = ActionStats.from_bounds(-0.03, 0.03, dim=2)
        self.k = k
        self.calls = 0
        self.done_now = False

    def encode_image(self, image):
        return torch.zeros(1, 4)

    def _p_right(self, a, plen):
        steps = torch.arange(a.shape[1])
        mask = (steps[None] < plen).float()
        mean_dx = (a[..., 0] * mask).sum(1) / max(plen, 1)
        return torch.sigmoid(self.k * mean_dx / 0.03)

    def score(self, image, candidates, questions, prefix_lengths=None, image_features=None):
        self.calls += 1
        a = torch.as_tensor(candidates, dtype=torch.float32)
        prefixes = prefix_lengths or [a.shape[1]]
        out = []
        for plen in prefixes:
            pr = self._p_right(a, plen)
            cols = []
            for q in questions:
                if q == RIGHT:
                    cols.append(pr)
                elif q == LEFT:
                    cols.append(1 - pr)
                else:
                    cols.append(torch.full_like(pr, 0.99 if self.done_now else 0.01))
            out.append(torch.stack(cols, -1))
        return torch.stack(out, 1)


IMAGE = np.zeros((180, 320, 3), np.uint8)
GO_RIGHT = Subgoal("go right", (Term(RIGHT, True, 0.8, done=True), Term(LEFT, False, 0.2)))


def value_fn(model=None, goal=GO_RIGHT, objective="logprob"):
    return ValueFunction(model or StubModel(), IMAGE, goal, horizon=16, subchunk=8, objective=objective)


def test_prefixes_are_multiples_of_the_subchunk_and_the_horizon():
    assert prefix_lengths(16, 8) == [8, 16]
    assert prefix_lengths(16, 5) == [5, 10, 15, 16]
    with pytest.raises(SwmctlError):
        prefix_lengths(0, 8)


def _summed_over_prefixes(model, a, term):
    """sum over the prefixes 8 and 16 of term(p(right)) per candidate, in float64."""
    return sum(term(model._p_right(a, plen).double()) for plen in (8, 16))


def test_value_is_the_weighted_desired_probability_summed_over_prefixes():
    model = StubModel()
    v = value_fn(model, objective="prob")  # the paper's value
    a = torch.zeros(3, 16, 2)
    a[0, :, 0] = 0.03  # right all the way
    a[1, :8, 0] = 0.03  # right, then stand still
    a[2, :, 0] = -0.03
    got = v(a)
    expect = _summed_over_prefixes(model, a, lambda pr: 0.8 * pr + 0.2 * pr)  # p(no | LEFT) = 1 - (1 - pr)
    assert torch.allclose(got, expect.float(), atol=1e-6)
    assert got[0] > got[1] > got[2]
    assert v.max_value == pytest.approx(2.0)
    assert v.calls == 1  # one batched call for all candidates, prefixes and questions


def test_log_value_is_the_weighted_log_probability_and_keeps_ranking_where_p_is_flat():
    model = StubModel(k=40.0)  # sharp: p(right) ~ 1e-17 for full-left, ~ 1e-9 for half-left
    # RIGHT only: the stub's 1 - p of LEFT rounds to 0 in float32 (what score_logodds avoids)
    goal = Subgoal("go right", (Term(RIGHT, True, 1.0, done=True),))
    v, vp = value_fn(model, goal), value_fn(model, goal, objective="prob")
    a = torch.zeros(3, 16, 2)
    a[0, :, 0] = 0.03
    a[1, :, 0] = -0.015  # left, but less far left than a[2]
    a[2, :, 0] = -0.03
    got = v(a)
    expect = _summed_over_prefixes(model, a, torch.log)
    # the stub has no score_logodds: log(p) comes from p clamped at 1e-12, so compare where p is above it
    assert torch.allclose(got[:2], expect[:2].float(), rtol=1e-4, atol=1e-5)
    assert got[0] > got[1] > got[2]  # the log still ranks the two hopeless candidates ...
    assert float(vp(a)[1] - vp(a)[2]) < 1e-6  # ... where the probabilities are tied at zero
    assert v.max_value == 0.0


def test_log_value_uses_the_models_exact_log_odds():
    class LogOddsStub(StubModel):
        def score_logodds(self, image, candidates, questions, prefix_lengths=None, image_features=None):
            p = self.score(image, candidates, questions, prefix_lengths, image_features).double()
            return (torch.log(p) - torch.log1p(-p)).float()

    model = LogOddsStub(k=4.0)
    a = torch.zeros(2, 16, 2)
    a[0, :, 0] = 0.01
    a[1, :, 0] = -0.02
    p = value_fn(model, objective="prob").desired_probs(a)
    logp = value_fn(model).desired_log_probs(a)
    assert torch.allclose(logp.exp(), p, atol=1e-6)


def test_unknown_objective_is_one_line_error():
    with pytest.raises(SwmctlError, match="unknown objective"):
        value_fn(objective="likelihood")


@pytest.mark.parametrize("name", ["mppi", "gradient"])
def test_planners_move_toward_the_better_actions(name):
    v = value_fn()
    zeros = np.zeros((16, 2), np.float32)
    settings = {"lr": 0.2, "iterations": 20} if name == "gradient" else {}
    res = get_planner(name, **settings).plan(v, zeros if name == "gradient" else None,
                                             torch.Generator().manual_seed(0))
    v_zero = float(v(torch.zeros(1, 16, 2))[0])
    assert res.value > v_zero + 0.2
    assert res.actions[:, 0].mean() > 0.01  # pushed right
    assert res.history == sorted(res.history)  # the best value never drops
    if name == "gradient":
        assert res.value_before == pytest.approx(v_zero, abs=1e-6)


@pytest.mark.parametrize("name, settings", [("mppi", {"init_std": 1.0, "std_max": 1.0}),
                                            ("gradient", {"lr": 5.0, "clip": 100.0})])
def test_plans_stay_inside_the_action_bounds(name, settings):
    v = value_fn(StubModel(k=50.0))
    wild = np.full((16, 2), 0.029, np.float32)
    res = get_planner(name, **settings).plan(v, wild, torch.Generator().manual_seed(1))
    assert res.actions.shape == (16, 2)
    assert np.all(res.actions <= 0.03 + 1e-7) and np.all(res.actions >= -0.03 - 1e-7)


def test_proposals_outside_the_bounds_are_clamped_and_bad_ones_rejected():
    v = value_fn()
    res = get_planner("gradient").plan(v, np.full((16, 2), 5.0, np.float32))
    assert np.abs(res.actions).max() <= 0.03 + 1e-7
    with pytest.raises(SwmctlError, match="shape"):
        get_planner("gradient").plan(v, np.zeros((15, 2), np.float32))
    with pytest.raises(SwmctlError, match="NaN"):
        get_planner("gradient").plan(v, np.full((16, 2), np.nan, np.float32))


def test_select_returns_the_best_proposal_unchanged_and_needs_proposals():
    v = value_fn()  # the stub's desired answer grows with pushing right
    props = np.zeros((4, 16, 2), np.float32)
    props[:, :, 0] = np.array([-0.02, 0.01, 0.025, -0.01], np.float32)[:, None]
    res = get_planner("select").plan(v, props)
    with torch.no_grad():
        values = v(torch.from_numpy(props))
    assert int(values.argmax()) == 2 and np.array_equal(res.actions, props[2])
    assert res.value == pytest.approx(float(values[2])) and res.value_before == pytest.approx(float(values[0]))
    assert res.model_calls == 2  # the first proposal's value, then all of them in one pass
    for bad in (None, props[:1]):
        with pytest.raises(SwmctlError, match="best of a base policy's samples"):
            get_planner("select").plan(v, bad)


def test_mppi_is_deterministic_by_seed():
    def run(seed):
        return get_planner("mppi").plan(value_fn(), None, torch.Generator().manual_seed(seed)).actions

    assert np.array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_planner_costs_are_counted_and_documented():
    v = value_fn()
    res = get_planner("mppi", iterations=8, samples=16).plan(v)
    assert res.model_calls == 9  # 8 iterations + the final mean
    res = get_planner("gradient", iterations=10).plan(v, np.zeros((16, 2), np.float32))
    assert res.model_calls == 12  # the proposal, 10 steps, the last step scored


def test_unknown_planner_and_bad_settings_are_one_line_errors():
    assert {"mppi", "gradient"} <= set(planner_names())
    with pytest.raises(SwmctlError, match="unknown planner"):
        get_planner("cem")
    with pytest.raises(SwmctlError, match="unknown planner option"):
        get_planner("mppi", bogus=1)
    with pytest.raises(SwmctlError, match="elites"):
        get_planner("mppi", samples=4, elites=8)


def test_set_reads_numbers_in_exponent_notation_as_numbers():
    from swmctl.planning.commands import parse_settings

    got = parse_settings(["lr=1e-6", "clip=2.5E3", "iterations=10", "temperature=0.1", "name=e5", "x=1.0e-2"])
    assert got == {"lr": 1e-6, "clip": 2500.0, "iterations": 10, "temperature": 0.1, "name": "e5", "x": 0.01}
    assert isinstance(got["iterations"], int)
    assert get_planner("gradient", **parse_settings(["lr=1e-6"])).lr == 1e-6
    with pytest.raises(SwmctlError, match="key=value"):
        parse_settings(["lr"])


def test_yaml_configs_read_exponent_floats_as_numbers(tmp_path):
    import yaml

    from swmctl.utils.io import read_yaml_mapping, yaml_load

    (tmp_path / "c.yaml").write_text("lr: 3e-4\nsteps: 10\nwd: 1.0e-2\nname: 1e\nbig: -2E+3\nv: 1.5\n")
    assert read_yaml_mapping(tmp_path / "c.yaml") == {"lr": 3e-4, "steps": 10, "wd": 0.01, "name": "1e",
                                                     "big": -2000.0, "v": 1.5}
    assert yaml.safe_load("x: 1e-4") == {"x": "1e-4"}  # PyYAML itself is unchanged
    assert yaml_load("[yes, 0x10, .inf]") == [True, 16, float("inf")]  # the rest is YAML 1.1 as before


def test_agent_executes_a_few_actions_and_advances_subgoals_on_zero_horizon_answers():
    model = StubModel()
    first = Subgoal("first", (Term(DONE, True, 1.0, done=True),))
    spec = TaskSpec("two_steps", "langtable", (first, GO_RIGHT))
    agent = PlanningAgent(model, spec, get_planner("mppi", iterations=2), horizon=16, subchunk=8, execute=4)
    agent.observe(IMAGE)
    chunk = agent.act(IMAGE)
    assert chunk.shape == (4, 2) and agent.subgoal_index == 0
    model.done_now = True
    agent.act(IMAGE)
    assert agent.subgoal_index == 1 and agent.stats.subgoal_switches == [4]
    assert agent.last is not None and agent.last.actions[:, 0].mean() > 0  # now planning to go right
    agent.reset(seed=0)
    assert agent.subgoal_index == 0 and agent.stats.plans == 0


def test_agent_goes_back_to_a_passed_subgoal_that_comes_undone_only_with_an_undo_threshold():
    """A dropped cube: the first subgoal's answer flips back to no after the switch. With an undo
    threshold the agent returns to it (and moves on again when it holds); without one it stays."""
    for undo, expected in ((0.1, [1, 0, 1]), (None, [1, 1, 1])):
        model = StubModel()
        first = Subgoal("first", (Term(DONE, True, 1.0, done=True),), undo_threshold=undo)
        agent = PlanningAgent(model, TaskSpec("two_steps", "langtable", (first, GO_RIGHT)),
                              get_planner("mppi", iterations=1), horizon=16, subchunk=8, execute=4)
        seen = []
        for done_now in (True, False, True):
            model.done_now = done_now
            agent.act(IMAGE)
            seen.append(agent.subgoal_index)
        assert seen == expected
        if undo is None:
            assert agent.stats.subgoal_reverts == [] and agent.stats.switched_from == [0]
        else:
            assert agent.stats.subgoal_reverts == [4] and agent.stats.subgoal_switches == [0, 8]
            assert agent.stats.switched_from == [0, 0]


def test_agent_hands_each_decision_to_its_on_decision_hook():
    model = StubModel()
    first = Subgoal("first", (Term(DONE, True, 1.0, done=True),))
    agent = PlanningAgent(model, TaskSpec("two_steps", "langtable", (first, GO_RIGHT)),
                          get_planner("mppi", iterations=1), horizon=16, subchunk=8, execute=4)
    seen = []
    agent.on_decision = seen.append
    for done_now in (False, True, True):
        model.done_now = done_now
        chunk = agent.act(IMAGE)
        assert np.array_equal(seen[-1].actions[:4], chunk)  # the hook sees the chunk that is executed
    assert [(d.step, d.subgoal_before, d.subgoal) for d in seen] == [(0, 0, 0), (4, 0, 1), (8, 1, 1)]
    assert all(d.features is not None and d.actions.shape == (16, 2) for d in seen)
    assert PlanningAgent.on_decision is None  # set on one instance only


def test_undo_threshold_lies_below_the_completion_threshold():
    goal = Subgoal("first", (Term(DONE, True, 1.0, done=True),))
    spec = TaskSpec("two_steps", "langtable", (goal, GO_RIGHT))
    undone = spec.with_undo_threshold(0.2)
    assert [g.undo_threshold for g in undone.subgoals] == [0.2, None]  # the final subgoal has no after
    assert spec.with_undo_threshold(None) is spec and "undone when p < 0.2" in undone.describe()
    assert undone.subgoals[0].is_undone(np.array([0.1])) and not undone.subgoals[0].is_undone(np.array([0.3]))
    assert not goal.is_undone(np.array([0.0]))  # no threshold: never undone
    with pytest.raises(SwmctlError, match="below the completion threshold 0.9"):
        spec.with_undo_threshold(0.9)
    with pytest.raises(SwmctlError, match="undo_threshold"):
        undone.with_done_threshold(0.15)  # lowering the completion test under the undo threshold
    with pytest.raises(SwmctlError, match=r"in \(0, 1\)"):
        spec.with_undo_threshold(-0.1)


class FixedProposer:
    def __init__(self):
        self.seen = 0

    def reset(self):
        self.seen = 0

    def observe(self, frame, info):
        self.seen += 1

    def propose(self, n, generator):
        return np.full((n, 16, 2), -0.01, np.float32)


def test_agent_with_a_proposer_refines_it_and_alone_executes_it():
    prop = FixedProposer()
    agent = PlanningAgent(StubModel(), TaskSpec("t", "langtable", (GO_RIGHT,)),
                          get_planner("gradient", lr=0.2, iterations=10), proposer=prop)
    agent.observe(IMAGE)
    agent.act(IMAGE)
    assert prop.seen == 1 and agent.stats.value_gain[0] > 0
    alone = PlanningAgent(None, TaskSpec("t", "langtable", (GO_RIGHT,)), None, proposer=FixedProposer())
    assert np.allclose(alone.act(IMAGE), -0.01)
