"""collect: storage layout, resume after an interruption (Ctrl-C and kill -9), bad input."""

import json
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from swmctl.data.collect import collect
from swmctl.data.store import TrajectoryStore
from swmctl.envs import CollectConfig
from swmctl.errors import SwmctlError

CFG = CollectConfig(env="langtable", policy="random", task="reach_blue_cube", max_steps=6)


def test_layout_is_robomimic_and_roundtrips(tmp_path):
    rep = collect(CFG, [0, 1, 2], tmp_path / "c", episodes_per_shard=2)
    assert rep.collected == 3 and not rep.interrupted
    man = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert [s["file"] for s in man["shards"]] == ["shard_00000.hdf5", "shard_00001.hdf5"]
    assert not list((tmp_path / "c" / "staging").iterdir())
    with h5py.File(tmp_path / "c" / "shard_00000.hdf5") as f:
        g = f["data/demo_0"]
        assert g["obs/rgb"].dtype == np.uint8 and g["obs/rgb"].shape[1:] == (180, 320, 3)
        assert g["obs/rgb"].compression == "gzip" and g["obs/rgb"].chunks == (1, 180, 320, 3)
        t = g.attrs["num_samples"]
        assert g["actions"].shape == (t, 2) and g["states/block_xy"].shape == (t + 1, 8, 2)
        assert g.attrs["env"] == "langtable" and g.attrs["policy"] == "random"
        assert json.loads(g.attrs["block_names"])[0] == "red_moon"
        assert json.loads(f["data"].attrs["env_args"])["env_name"] == "langtable"
    with TrajectoryStore(tmp_path / "c") as store:
        assert store.seeds == [0, 1, 2]
        ep = store.load(1)
        assert ep.rgb.shape[0] == ep.num_steps + 1
        assert np.array_equal(store.frames(1, slice(0, 2)), ep.rgb[:2])
        assert ep.attrs["task"] == "reach_blue_cube"


def test_rerun_skips_finished_episodes(tmp_path):
    collect(CFG, [0, 1], tmp_path / "c")
    rep = collect(CFG, [0, 1, 2], tmp_path / "c")
    assert rep.skipped == 2 and rep.collected == 1
    assert TrajectoryStore(tmp_path / "c").seeds == [0, 1, 2]


def test_ctrl_c_keeps_finished_episodes_and_resume_matches_fresh_run(tmp_path):
    seeds = list(range(5))

    def interrupt_after_two(res, report):
        if report.collected == 2:
            raise KeyboardInterrupt

    rep = collect(CFG, seeds, tmp_path / "a", episodes_per_shard=10, on_episode=interrupt_after_two)
    assert rep.interrupted and rep.collected == 2
    rep2 = collect(CFG, seeds, tmp_path / "a", episodes_per_shard=10)
    assert rep2.skipped == 2 and rep2.collected == 3
    collect(CFG, seeds, tmp_path / "fresh")
    a, b = TrajectoryStore(tmp_path / "a"), TrajectoryStore(tmp_path / "fresh")
    assert a.seeds == b.seeds == seeds
    for s in seeds:
        ea, eb = a.load(s), b.load(s)
        assert np.array_equal(ea.rgb, eb.rgb) and np.array_equal(ea.actions, eb.actions)


def test_kill_9_loses_at_most_the_episode_in_flight(tmp_path):
    out = tmp_path / "k"
    cmd = [sys.executable, "-m", "swmctl", "collect", "--env", "langtable", "--policy", "random",
           "--task", "reach_blue_cube", "--max-steps", "30", "--seeds", "0-39", "--episodes-per-shard", "3",
           "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            staged = list((out / "staging").glob("ep_*.hdf5")) if (out / "staging").exists() else []
            shards = list(out.glob("shard_*.hdf5"))
            if shards and staged:
                break
            time.sleep(0.05)
        else:
            pytest.fail("collect made no progress")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    man = json.loads((out / "manifest.json").read_text())
    kept = len(man["episodes"]) + len(list((out / "staging").glob("ep_*.hdf5")))
    assert 0 < kept < 40
    # resume: the rest is collected, nothing is duplicated, every file opens
    r = subprocess.run(cmd[:-6] + ["--seeds", "0-39", "--episodes-per-shard", "3", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    store = TrajectoryStore(out)
    assert store.seeds == list(range(40))
    assert sum(len(s["seeds"]) for s in store.manifest["shards"]) == 40
    assert not [p for p in out.rglob("*") if p.name.endswith(".partial")]
    assert store.load(39).num_steps <= 30


def test_another_config_into_the_same_folder_is_refused(tmp_path):
    collect(CFG, [0], tmp_path / "c")
    with pytest.raises(SwmctlError, match="different collection"):
        collect(CollectConfig(env="langtable", policy="expert", task="reach_blue_cube", max_steps=6), [1], tmp_path / "c")


@pytest.mark.parametrize("cfg, msg", [
    (CollectConfig(env="mars", policy="random"), "unknown env"),
    (CollectConfig(env="langtable", policy="expert"), "needs --task"),
    (CollectConfig(env="langtable", policy="dance", task="reach_blue_cube"), "unknown policy"),
    (CollectConfig(env="langtable", policy="expert", task="reach_purple_cube"), "ood"),
    (CollectConfig(env="langtable", policy="noisy", task="reach_blue_cube", random_prob=2.0), "random-prob"),
])
def test_bad_configs(tmp_path, cfg, msg):
    with pytest.raises(SwmctlError, match=msg):
        collect(cfg, [0], tmp_path / "c")


def test_out_is_a_file(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(SwmctlError, match="not a folder"):
        collect(CFG, [0], tmp_path / "f")


def test_store_errors(tmp_path):
    with pytest.raises(SwmctlError, match="no such"):
        TrajectoryStore(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SwmctlError, match="manifest"):
        TrajectoryStore(tmp_path / "empty")
    (tmp_path / "empty" / "manifest.json").write_text("{not json")
    with pytest.raises(SwmctlError, match="corrupt"):
        TrajectoryStore(tmp_path / "empty")


def test_noisy_expert_differs_from_expert_but_is_deterministic(tmp_path):
    noisy = CollectConfig(env="langtable", policy="noisy", task="reach_blue_cube", max_steps=8, noise_scale=0.01,
                          random_prob=0.3)
    expert = CollectConfig(env="langtable", policy="expert", task="reach_blue_cube", max_steps=8)
    collect(noisy, [3], tmp_path / "n1")
    collect(noisy, [3], tmp_path / "n2")
    collect(expert, [3], tmp_path / "e")
    a1 = TrajectoryStore(tmp_path / "n1").load(3).actions
    a2 = TrajectoryStore(tmp_path / "n2").load(3).actions
    ae = TrajectoryStore(tmp_path / "e").load(3).actions
    assert np.array_equal(a1, a2)
    n = min(len(a1), len(ae))
    assert not np.allclose(a1[:n], ae[:n])
    assert np.all(np.abs(a1) <= 0.03 + 1e-7)
