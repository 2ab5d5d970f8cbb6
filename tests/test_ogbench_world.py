"""OGBench cube world end to end: determinism, replay agreement, the collect pipeline, gymnasium."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("ogbench")

from swmctl.envs import CollectConfig, get_world  # noqa: E402

WORLD = get_world("ogbench")
STEPS = 8


def _cfg(**kw) -> CollectConfig:  # noqa: ANN003
    kw.setdefault("max_steps", STEPS)
    return WORLD.check_config(CollectConfig(env="ogbench", **kw))


@pytest.fixture(scope="module")
def stack_ep():  # noqa: ANN201
    return WORLD.collect_episode(_cfg(policy="noisy", task="stack_blue_yellow"), 5)


def _assert_same(a, b) -> None:  # noqa: ANN001
    assert np.array_equal(a.rgb, b.rgb)
    assert np.array_equal(a.actions, b.actions)
    assert set(a.states) == set(b.states)
    for k in a.states:
        assert np.array_equal(a.states[k], b.states[k]), k
    assert a.attrs == b.attrs


def test_episode_layout(stack_ep) -> None:
    ep, tm = stack_ep
    assert ep.rgb.shape == (STEPS + 1, 224, 224, 3) and ep.rgb.dtype == np.uint8
    assert ep.actions.shape == (STEPS, 5) and np.abs(ep.actions).max() <= 1.0
    assert set(ep.states) == {"gripper_pos", "gripper_opening", "cube_pos", "cube_yaw", "grasped",
                              "gripper_touching", "cube_touching", "qpos", "qvel"}
    a = ep.attrs
    assert a["env"] == "ogbench" and a["seed"] == 5 and a["policy"] == "noisy" and a["task"] == "stack_blue_yellow"
    assert a["cube_names"] == ["red", "blue", "yellow", "green"] and a["background"] == "default" and a["ood"] is False
    assert isinstance(a["success"], bool)
    assert tm.total >= tm.render + tm.physics > 0
    # Non-trivial start: blue is not on yellow, no cube touches another or the gripper.
    s = ep.states
    assert not s["cube_touching"][0].any() and not s["gripper_touching"][0].any()
    assert np.allclose(s["cube_pos"][0, :, 2], 0.02, atol=2e-3)
    assert np.linalg.norm(s["cube_pos"][0, 1, :2] - s["cube_pos"][0, 2, :2]) >= 0.07 - 1e-6


def test_same_seed_same_episode(stack_ep) -> None:
    ep, _ = stack_ep
    other, _ = WORLD.collect_episode(_cfg(policy="random"), 6)  # run something else in between
    again, _ = WORLD.collect_episode(_cfg(policy="noisy", task="stack_blue_yellow"), 5)
    _assert_same(ep, again)
    assert not np.array_equal(ep.states["cube_pos"][0], other.states["cube_pos"][0])
    assert not np.array_equal(ep.rgb[0], other.rgb[0])


@pytest.mark.parametrize("policy", ["play", "random", "expert"])
def test_other_policies_deterministic(policy: str) -> None:
    cfg = _cfg(policy=policy, task="reach_green", max_steps=4)
    a, _ = WORLD.collect_episode(cfg, 11)
    b, _ = WORLD.collect_episode(cfg, 11)
    _assert_same(a, b)
    assert np.abs(np.diff(a.states["gripper_pos"], axis=0)).max() > 1e-4  # it moved


def test_mix_alternates_noisy_and_play() -> None:
    cfg = _cfg(policy="mix", task="reach_red", max_steps=2)
    assert WORLD.collect_episode(cfg, 4)[0].attrs["sub_policy"] == "noisy"
    assert WORLD.collect_episode(cfg, 7)[0].attrs["sub_policy"] == "play"


def test_replay_matches_stored_frames_and_labels(stack_ep) -> None:
    from swmctl.envs.ogbench_cube.predicates import compute_states
    from swmctl.envs.ogbench_cube.render import FrameRenderer

    ep, _ = stack_ep
    fresh = FrameRenderer(ood=False, fast=True)  # a new GL context and MjData, not the cached one
    order = np.arange(len(ep.rgb))[::-1]  # reversed: a frame depends on its state only
    frames = np.stack([fresh.render(ep.states["qpos"][t], ep.states["qvel"][t]) for t in order])[::-1]
    fresh.close()
    assert np.array_equal(frames, ep.rgb)
    states, _ = compute_states(fresh.model, ep.states["qpos"][order], ep.states["qvel"][order])
    for k in ep.states:
        assert np.array_equal(states[k][::-1], ep.states[k]), k


CUBE_RGB = np.array([[0.96, 0.26, 0.33], [0.35, 0.55, 0.91], [0.76, 0.96, 0.04], [0.06, 0.74, 0.21]])


def test_cube_labels_land_on_cube_coloured_pixels(stack_ep) -> None:
    from swmctl.envs.ogbench_cube.camera import image_positions, project
    from swmctl.envs.ogbench_cube.render import get_renderer

    ep, _ = stack_ep
    r = get_renderer()
    hits = 0
    for t in (0, len(ep.rgb) - 1):
        r.render(ep.states["qpos"][t], ep.states["qvel"][t])  # loads the state into r.data
        for i in range(4):
            top = ep.states["cube_pos"][t, i].astype(np.float64) + (0, 0, 0.02)  # the visible top face
            v, u = np.round(project(r.model, r.data, top, 224)).astype(int)
            px = ep.rgb[t, v - 1: v + 2, u - 1: u + 2].reshape(-1, 3).mean(0) / 255.0
            chroma = px / max(px.sum(), 1e-6)
            ref = CUBE_RGB / CUBE_RGB.sum(1, keepdims=True)
            hits += int(np.argmin(np.linalg.norm(ref - chroma, axis=1)) == i and px.max() > 0.3)
    assert hits >= 7, f"only {hits}/8 cube labels project onto pixels of their colour"
    # the fixed-camera shortcut used for training targets agrees with the per-frame projection
    norm = image_positions(ep.states)
    r.render(ep.states["qpos"][-1], ep.states["qvel"][-1])
    top = ep.states["cube_pos"][-1].astype(np.float64) + (0, 0, 0.02)
    assert np.allclose((norm[-1, :4] + 1) / 2 * 224, project(r.model, r.data, top, 224), atol=1e-3)


def test_ood_changes_background_not_state() -> None:
    a, _ = WORLD.collect_episode(_cfg(policy="random", max_steps=1), 3)
    b, _ = WORLD.collect_episode(_cfg(policy="random", max_steps=1, ood=True), 3)
    assert b.attrs["background"] == "ood" and b.attrs["ood"] is True
    for k in a.states:
        assert np.array_equal(a.states[k], b.states[k]), k
    changed = np.abs(a.rgb[0].astype(int) - b.rgb[0].astype(int)).sum(-1) > 30
    assert changed.mean() > 0.5  # most of the image is floor


def test_collect_pipeline_roundtrip(tmp_path) -> None:
    from swmctl.data.collect import collect
    from swmctl.data.store import TrajectoryStore

    cfg = CollectConfig(env="ogbench", policy="expert", task="reach_red_cube", max_steps=3)
    rep = collect(cfg, [0, 1], tmp_path / "c", workers=1)
    assert rep.collected == 2 and rep.render_s > 0
    with TrajectoryStore(tmp_path / "c") as st:
        ep = st.load(1)
        assert ep.attrs["task"] == "reach_red" and ep.rgb.shape == (4, 224, 224, 3)
        assert ep.states["cube_touching"].dtype == np.bool_ and ep.states["qpos"].dtype == np.float64
        direct, _ = WORLD.collect_episode(WORLD.check_config(cfg), 1)
        assert np.array_equal(ep.rgb, direct.rgb) and np.array_equal(ep.states["qpos"], direct.states["qpos"])
    assert collect(cfg, [0, 1], tmp_path / "c").skipped == 2  # resumable


def test_gymnasium_env_checker() -> None:
    from gymnasium.utils.env_checker import check_env

    from swmctl.envs.ogbench_cube.gym_env import CubeWorldEnv

    env = CubeWorldEnv(task="reach_red", max_steps=3)
    check_env(env, skip_render_check=False)
    f0, info = env.reset(seed=1)
    assert f0.shape == (224, 224, 3) and set(info) == {"state", "success"}
    f1, _ = env.reset(seed=1)
    assert np.array_equal(f0, f1)
    _, r, term, trunc, _ = env.step(np.zeros(5, np.float32))
    assert r == 0.0 and not term and not trunc


def test_stacking_reports_its_subgoal_progress() -> None:
    """info["subgoal_index"] of a stacking task: 0, then 1 while the expert holds the cube, 2 on
    success; a reach task has none."""
    from swmctl.envs.ogbench_cube.gym_env import CubeWorldEnv
    from swmctl.envs.ogbench_cube.oracles import ExpertPolicy

    env = CubeWorldEnv(task="stack_blue_yellow", max_steps=120, terminate_on_success=True)
    env.render_frames = False
    _, info = env.reset(seed=2)
    assert info["subgoal_index"] == 0 and [g["kind"] for g in info["task"]["subgoals"]] == ["grasp", "place"]
    oracle = ExpertPolicy(env.task)
    oracle.reset(env.sim, *env.sim_reading)
    seen = [0]
    for _ in range(120):
        _, _, term, trunc, info = env.step(oracle.act(env.sim, *env.sim_reading))
        held = bool(info["state"]["grasped"][env.task.cube])
        assert info["subgoal_index"] == (2 if info["success"] else int(held))
        seen.append(info["subgoal_index"])
        if term or trunc:
            break
    assert term and seen[-1] == 2 and 1 in seen and seen.index(1) < seen.index(2)
    assert "subgoal_index" not in CubeWorldEnv(task="reach_red").reset(seed=2)[1]
