"""LangTable: determinism, clipping, success predicates, the gymnasium checker, oracles."""

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from swmctl.envs.langtable import LangTableEnv, parse_task
from swmctl.envs.langtable.blocks import BLOCK_SETS
from swmctl.envs.langtable.env import ACTION_LIMIT
from swmctl.envs.langtable.oracles import run_oracle
from swmctl.envs.langtable.tasks import TaskProgress, subgoal_done, subgoal_to_go
from swmctl.errors import SwmctlError


@pytest.fixture(scope="module")
def env():
    e = LangTableEnv(task="push_red_moon_to_blue_cube")
    yield e
    e.close()


def rollout(env, seed, steps=15):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    frames, states = [obs], [env.state()]
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-0.03, 0.03, 2))
        frames.append(obs)
        states.append(env.state())
    return np.stack(frames), states


def test_same_seed_identical_frames_and_states(env):
    f1, s1 = rollout(env, 7)
    rollout(env, 99)  # something else in between must not leak into the next episode
    f2, s2 = rollout(env, 7)
    assert np.array_equal(f1, f2)
    for a, b in zip(s1, s2):
        for k in a:
            assert np.array_equal(a[k], b[k]), k


def test_different_seeds_differ(env):
    f1, _ = rollout(env, 1, steps=0)
    f2, _ = rollout(env, 2, steps=0)
    assert not np.array_equal(f1, f2)


def test_observation_and_state_shapes(env):
    obs, info = env.reset(seed=0)
    assert obs.shape == (180, 320, 3) and obs.dtype == np.uint8
    assert info["block_xy"].shape == (8, 2) and info["block_yaw"].shape == (8,)
    assert info["peg_xy"].shape == (2,)
    assert info["block_names"] == list(BLOCK_SETS["train"])


def test_actions_are_clipped(env):
    env.reset(seed=3)
    start = env.scene.target.copy()
    env.step(np.array([1.0, -1.0]))
    assert np.allclose(env.scene.target - start, [ACTION_LIMIT, -ACTION_LIMIT])
    # the peg target never leaves the workspace, however far it is pushed
    for _ in range(40):
        env.step(np.array([0.03, 0.03]))
    assert env.scene.target[0] == pytest.approx(0.60) and env.scene.target[1] == pytest.approx(0.3048)
    assert np.linalg.norm(env.state()["peg_xy"] - env.scene.target) < 0.01


def test_bad_actions_raise(env):
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError):
        env.step(np.zeros(3))


def test_gymnasium_env_checker():
    e = LangTableEnv(task="reach_blue_cube")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(e)
    e.close()


NAMES = tuple(BLOCK_SETS["train"])


def layout(**positions):
    """Blocks far apart on a grid, then the named ones moved to the given xy."""
    xy = np.array([[0.2 + 0.1 * (i % 4), -0.25 + 0.15 * (i // 4)] for i in range(8)], dtype=np.float64)
    for name, p in positions.items():
        xy[NAMES.index(name)] = p
    return xy


def test_success_predicates_on_constructed_states():
    reach = parse_task("reach_blue_cube").subgoals[0]
    bc = layout()[NAMES.index("blue_cube")]
    assert subgoal_done(reach, NAMES, bc + [0.049, 0], layout())
    assert not subgoal_done(reach, NAMES, bc + [0.051, 0], layout())

    push = parse_task("push_red_moon_to_blue_cube").subgoals[0]
    assert subgoal_done(push, NAMES, np.zeros(2), layout(red_moon=bc + [0, 0.074]))
    assert not subgoal_done(push, NAMES, np.zeros(2), layout(red_moon=bc + [0, 0.076]))

    sep = parse_task("separate_green_star_from_red_moon_and_blue_cube").subgoals[0]
    gs = np.array([0.4, 0.0])
    assert subgoal_done(sep, NAMES, np.zeros(2), layout(green_star=gs, red_moon=gs + [0.101, 0], blue_cube=gs - [0, 0.11]))
    assert not subgoal_done(sep, NAMES, np.zeros(2), layout(green_star=gs, red_moon=gs + [0.099, 0], blue_cube=gs - [0, 0.11]))


def test_distance_to_go_on_constructed_states():
    bc = layout()[NAMES.index("blue_cube")]
    reach = parse_task("reach_blue_cube").subgoals[0]
    assert subgoal_to_go(reach, NAMES, bc + [0.08, 0], layout()) == pytest.approx(0.03)
    assert subgoal_to_go(reach, NAMES, bc + [0.049, 0], layout()) == 0.0
    push = parse_task("push_red_moon_to_blue_cube").subgoals[0]
    assert subgoal_to_go(push, NAMES, np.zeros(2), layout(red_moon=bc + [0, 0.1])) == pytest.approx(0.025)
    assert subgoal_to_go(push, NAMES, np.zeros(2), layout(red_moon=bc + [0, 0.074])) == 0.0
    sep = parse_task("separate_green_star_from_red_moon_and_blue_cube").subgoals[0]
    gs = np.array([0.4, 0.0])
    # the closest avoid block decides: 0.06 from the centre, 0.04 short of 0.1
    state = layout(green_star=gs, red_moon=gs + [0.06, 0], blue_cube=gs - [0, 0.2])
    assert subgoal_to_go(sep, NAMES, np.zeros(2), state) == pytest.approx(0.04)
    # a multi-step task measures its current subgoal, 0 once all are done
    prog = TaskProgress(parse_task("push_red_moon_to_blue_cube_then_green_star_to_yellow_star"))
    ys = layout()[NAMES.index("yellow_star")]
    first = layout(red_moon=bc + [0.03, 0], green_star=ys + [0.1, 0])
    prog.update(1, NAMES, np.zeros(2), first)
    assert prog.to_go(NAMES, np.zeros(2), first) == pytest.approx(0.025)
    both = layout(red_moon=bc + [0.03, 0], green_star=ys + [0.03, 0])
    assert prog.update(2, NAMES, np.zeros(2), both) and prog.to_go(NAMES, np.zeros(2), both) == 0.0


def test_info_reports_progress_after_the_step_that_made_it():
    """``subgoal_index`` and ``subgoal_to_go`` describe the state after the step (the oracle and
    the evaluation's switch check read them): on the step that succeeds they already say done."""
    from swmctl.envs.langtable.oracles import TaskOracle

    env = LangTableEnv(task="push_red_moon_to_blue_cube", render_mode=None)
    _, info = env.reset(seed=3)
    assert info["subgoal_to_go"] > 0.02 and info["subgoal_index"] == 0
    oracle = TaskOracle()
    oracle.reset(info, np.random.default_rng(3))
    to_go = [info["subgoal_to_go"]]
    while not info["success"] and len(to_go) <= env.max_steps:
        _, _, _, _, info = env.step(oracle.act(info))
        to_go.append(info["subgoal_to_go"])
    assert info["success"] and info["subgoal_index"] == 1 and to_go[-1] == 0.0
    assert min(to_go[:-1]) > 0  # not done before the success step


def test_multistep_subgoals_must_come_in_order():
    task = parse_task("push_red_moon_to_blue_cube_then_green_star_to_yellow_star")
    prog = TaskProgress(task)
    bc, ys = layout()[NAMES.index("blue_cube")], layout()[NAMES.index("yellow_star")]
    second_only = layout(green_star=ys + [0.03, 0])
    assert not prog.update(1, NAMES, np.zeros(2), second_only) and prog.index == 0
    first = layout(red_moon=bc + [0.03, 0])
    assert not prog.update(2, NAMES, np.zeros(2), first) and prog.index == 1
    both = layout(red_moon=bc + [0.03, 0], green_star=ys + [0.03, 0])
    assert prog.update(3, NAMES, np.zeros(2), both) and prog.done_at == [2, 3]


@pytest.mark.parametrize("bad", ["reach_red", "push_red_moon", "push_red_moon_to_red_moon", "fly_blue_cube",
                                 "reach_orange_cube", "separate_red_moon_from_red_moon"])
def test_bad_task_names(bad):
    with pytest.raises(SwmctlError):
        parse_task(bad)


def test_block_set_mismatch_is_a_clear_error():
    with pytest.raises(SwmctlError, match="--ood"):
        LangTableEnv(task="push_blue_star_to_red_cube")
    e = LangTableEnv(task="push_blue_star_to_red_cube", ood=True)
    _, info = e.reset(seed=0)
    assert "purple_cube" in info["block_names"]
    e.close()


@pytest.mark.parametrize("task", ["reach_blue_cube", "separate_green_star", "push_red_moon_to_blue_cube"])
def test_tasks_start_unsolved_and_the_oracle_solves_them(task):
    env = LangTableEnv(task=task, render_mode=None)
    solved = 0
    for seed in range(5):
        success, _, start = run_oracle(env, seed)
        assert not start["success"]
        solved += success
    env.close()
    assert solved == 5


def test_separate_reset_places_avoid_blocks_touching():
    env = LangTableEnv(task="separate_green_star", render_mode=None)
    _, info = env.reset(seed=4)
    g = info["task"]["subgoals"][0]
    assert len(g["avoid"]) == 2 and g["block"] == "green_star"
    c = info["block_xy"][info["block_names"].index("green_star")]
    for a in g["avoid"]:
        assert np.linalg.norm(info["block_xy"][info["block_names"].index(a)] - c) < 0.08
    env.close()


def test_play_policy_moves_blocks_for_the_whole_episode(tmp_path):
    from swmctl.data.collect import collect
    from swmctl.data.store import TrajectoryStore
    from swmctl.envs import CollectConfig

    cfg = CollectConfig(env="langtable", policy="play", max_steps=60)
    collect(cfg, [0], tmp_path / "p")
    ep = TrajectoryStore(tmp_path / "p").load(0)
    assert ep.num_steps == 60  # play does not stop early
    moved = np.linalg.norm(ep.states["block_xy"][-1] - ep.states["block_xy"][0], axis=1)
    assert (moved > 0.04).sum() >= 1


def test_image_positions_land_on_each_blocks_colour(env):
    from swmctl.envs.langtable.blocks import COLORS, color_of
    from swmctl.envs.langtable.world import WORLD

    obs, info = env.reset(seed=5)
    pos = WORLD.image_positions({k: v[None] for k, v in env.state().items()}, {"block_names": info["block_names"]})[0]
    assert pos.shape == (9, 2) and np.all(np.abs(pos) <= 1)
    palette = np.array(list(COLORS.values()))
    hits = 0
    for (r, c), name in zip(pos[:8], info["block_names"]):
        row, col = int((r + 1) / 2 * 180), int((c + 1) / 2 * 320)
        px = obs[row - 1:row + 2, col - 1:col + 2].reshape(-1, 3).mean(0) / 255
        nearest = list(COLORS)[int(np.argmin(np.linalg.norm(palette / palette.sum(1, keepdims=True) - px / px.sum(), axis=1)))]
        hits += nearest == color_of(name)
    assert hits >= 7, hits
    assert WORLD.object_names({"block_names": ["red_moon"]}) == ["red moon"]
