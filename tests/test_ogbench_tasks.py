"""Task grammar and config checks of the OGBench cube world (no MuJoCo needed)."""

from __future__ import annotations

import pytest

from swmctl.envs import CollectConfig, get_world
from swmctl.envs.ogbench_cube.tasks import Task, parse_task
from swmctl.errors import SwmctlError


@pytest.mark.parametrize("name", ["reach_red", "reach_red_cube", "REACH_Red", "reach_red_cube_"])
def test_reach_names(name: str) -> None:
    assert parse_task(name) == Task("reach", 0)
    assert parse_task(name).name == "reach_red"


@pytest.mark.parametrize("name", ["stack_blue_yellow", "stack_blue_cube_yellow_cube", "stack_blue_on_yellow",
                                  "stack_blue_cube_on_yellow_cube"])
def test_stack_names(name: str) -> None:
    t = parse_task(name)
    assert (t.kind, t.cube, t.base) == ("stack", 1, 2)
    assert t.name == "stack_blue_yellow"


@pytest.mark.parametrize("name", ["reach_purple", "reach", "push_red", "stack_red", "stack_red_red",
                                  "stack_red_blue_green", "reach_cube_red", "", "reach_red_on"])
def test_bad_task_names(name: str) -> None:
    with pytest.raises(SwmctlError) as e:
        parse_task(name)
    msg = str(e.value)
    assert "\n" not in msg
    assert "reach_" in msg and "stack_" in msg  # lists the valid forms
    if "purple" in name:
        assert "red, blue, yellow, green" in msg


def _check(**kw):  # noqa: ANN202
    return get_world("ogbench").check_config(CollectConfig(env="ogbench", **kw))


def test_check_config_defaults() -> None:
    cfg = _check(policy="noisy", task="stack_blue_cube_on_yellow_cube")
    assert cfg.task == "stack_blue_yellow"
    assert cfg.max_steps == 200
    assert cfg.noise_scale == 0.1 and cfg.random_prob == 0.1
    assert cfg.extra == {"render": "replay"}
    assert _check(policy="expert", task="reach_green").noise_scale is None
    assert _check(policy="play").task is None
    assert _check(policy="random", max_steps=7).max_steps == 7
    assert _check(policy="mix", task="reach_red").noise_scale == 0.1
    assert get_world("ogbench").check_config(cfg) == cfg  # idempotent (resume compares configs)


@pytest.mark.parametrize("kw, words", [
    (dict(policy="expert"), "needs --task"),
    (dict(policy="mix"), "needs --task"),
    (dict(policy="teleop", task="reach_red"), "expert, noisy, play, random, mix"),
    (dict(policy="expert", task="reach_red", noise_scale=0.2), "noisy and mix"),
    (dict(policy="noisy", task="reach_red", random_prob=1.5), "random_prob"),
    (dict(policy="random", max_steps=0), "max-steps"),
    (dict(policy="random", extra={"render": "fancy"}), "replay, replay_full, inline"),
    (dict(policy="expert", task="reach_orange"), "colours are"),
])
def test_check_config_errors(kw: dict, words: str) -> None:
    with pytest.raises(SwmctlError, match=words):
        _check(**kw)
