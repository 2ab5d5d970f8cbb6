"""Random floors for OGBench (``collect --random-floor``, ``swmctl random-floors``): the colours hold
the OOD hue out, the renderer recolours exactly the floor, and a re-rendered copy equals a
collection made with random floors."""

from __future__ import annotations

import json
import sys
import subprocess
from pathlib import Path

import numpy as np
import pytest

from swmctl.envs.ogbench_cube.floor import (
    DEFAULT_FLOOR,
    HELD_OUT_HALF_WIDTH,
    OOD_FLOOR,
    held_out_hue,
    hue_deg,
    hue_distance,
    random_floor,
    recolour_checker,
    to_uint8,
)


def test_random_floors_are_seeded_varied_and_never_near_the_ood_hue() -> None:
    floors = [random_floor(s) for s in range(3000)]
    assert floors[7] == random_floor(7) and floors[7] != floors[8]
    hues = np.array([hue_deg(f[0]) for f in floors if max(f[0]) - min(f[0]) > 1e-3])
    assert len(hues) > 2900
    gaps = np.array([hue_distance(h, held_out_hue()) for h in hues])
    assert gaps.min() >= HELD_OUT_HALF_WIDTH - 1e-6
    # the rest of the hue circle is covered: every 30-degree bin outside the band is hit
    outside = [b for b in range(0, 360, 30) if hue_distance(b + 15, held_out_hue()) > HELD_OUT_HALF_WIDTH + 15]
    counts = np.histogram(hues, bins=np.arange(0, 361, 30))[0]
    assert all(counts[b // 30] > 50 for b in outside)
    for rgb1, rgb2 in floors[:200]:
        assert all(0 <= c <= 1 for c in (*rgb1, *rgb2)) and max(rgb2) >= max(rgb1)  # the second square is lighter


def test_recolour_checker_swaps_the_two_colours_and_keeps_the_grid_lines() -> None:
    tex = np.zeros((4, 4, 3), np.uint8)
    tex[:] = to_uint8(DEFAULT_FLOOR[0])
    tex[::2, ::2] = to_uint8(DEFAULT_FLOOR[1])
    tex[3, :] = 204  # a grid line
    out = recolour_checker(tex, DEFAULT_FLOOR, OOD_FLOOR)
    assert np.array_equal(out[0, 0], to_uint8(OOD_FLOOR[1])) and np.array_equal(out[1, 1], to_uint8(OOD_FLOOR[0]))
    assert np.array_equal(out[3], tex[3])
    with pytest.raises(ValueError, match="no pixel"):
        recolour_checker(out, DEFAULT_FLOOR, OOD_FLOOR)  # the old colours are gone now


pytest.importorskip("ogbench")


@pytest.fixture(scope="module")
def scene():  # noqa: ANN201
    from swmctl.envs.ogbench_cube.env import make_cube_env

    env = make_cube_env()
    env.reset(seed=3)
    return env._data.qpos.copy()[None], env._data.qvel.copy()[None]


def test_the_ood_floor_by_recolouring_is_the_ood_scene(scene) -> None:  # noqa: ANN001
    from swmctl.envs.ogbench_cube.render import get_renderer

    qpos, qvel = scene
    r = get_renderer()
    before = r.render_many(qpos, qvel)
    ood = r.render_many(qpos, qvel, floor=OOD_FLOOR)
    assert np.array_equal(ood, get_renderer(ood=True).render_many(qpos, qvel))  # byte for byte
    assert np.array_equal(r.render_many(qpos, qvel), before)  # back on its own floor afterwards
    other = r.render_many(qpos, qvel, floor=random_floor(11))
    changed = np.abs(other[0].astype(int) - before[0].astype(int)).sum(-1) > 0
    assert 0.5 < changed.mean() < 0.995  # the floor changed, the cubes and the gripper did not


def _collect(out: Path, seeds: list[int], random: bool):  # noqa: ANN202
    from swmctl.data.collect import collect
    from swmctl.envs import CollectConfig

    cfg = CollectConfig(env="ogbench", policy="noisy", task="stack_blue_yellow", max_steps=4, branches=2,
                        branch_every=2, branch_horizon=3, extra={"floor": "random"} if random else {})
    return collect(cfg, seeds, out, workers=1)


def test_a_re_rendered_copy_is_the_random_floor_collection(tmp_path) -> None:
    from swmctl.data.store import TrajectoryStore
    from swmctl.envs.ogbench_cube.rerender import rerender_random_floors

    _collect(tmp_path / "plain", [0, 1], random=False)
    rep = rerender_random_floors(tmp_path / "plain", tmp_path / "copy")
    assert rep.rendered == 2 and rep.frames == 10
    _collect(tmp_path / "direct", [1], random=True)
    manifest = lambda p: json.loads((tmp_path / p / "manifest.json").read_text())  # noqa: E731
    assert manifest("copy")["config"] == manifest("direct")["config"]
    assert manifest("copy")["config"]["extra"] == {"render": "replay", "floor": "random"}
    with TrajectoryStore(tmp_path / "plain") as a, TrajectoryStore(tmp_path / "copy") as b, \
            TrajectoryStore(tmp_path / "direct") as d:
        pa, pb, pd = a.load(1), b.load(1), d.load(1)
        assert np.array_equal(pb.rgb, pd.rgb) and not np.array_equal(pb.rgb, pa.rgb)
        assert np.array_equal(pb.actions, pa.actions)
        for k in pa.states:
            assert np.array_equal(pb.states[k], pa.states[k]), k
        assert np.array_equal(pb.branches.actions, pa.branches.actions)
        assert pb.attrs["background"] == "random" and pb.attrs["floor_rgb"] == [list(c) for c in random_floor(1)]
        assert pb.attrs == pd.attrs
        assert not np.array_equal(b.load(0).rgb[0], pb.rgb[0])  # each episode its own floor
    assert rerender_random_floors(tmp_path / "plain", tmp_path / "copy").skipped == 2  # resumable
    assert _collect(tmp_path / "copy", [1, 2], random=True).skipped == 1  # and collect extends it


def _cli(*args: str) -> tuple[int, str]:
    p = subprocess.run([sys.executable, "-m", "swmctl", *args], capture_output=True, text=True)
    return p.returncode, p.stderr.strip()


def test_bad_floor_requests_are_one_line_errors(tmp_path) -> None:
    code, err = _cli("collect", "--env", "ogbench", "--policy", "random", "--random-floor", "--ood",
                     "--out", str(tmp_path / "x"), "--no-progress")
    assert code == 2 and "exclude each other" in err and len(err.splitlines()) == 1
    code, err = _cli("collect", "--env", "langtable", "--policy", "random", "--random-floor",
                     "--out", str(tmp_path / "y"), "--no-progress")
    assert code == 2 and "OGBench option" in err and len(err.splitlines()) == 1
    code, err = _cli("random-floors", str(tmp_path / "missing"), "--out", str(tmp_path / "z"), "--no-progress")
    assert code == 2 and "not a collection" in err and len(err.splitlines()) == 1
