"""Base diffusion policy: schedulers, normalisation, episode windows, persistence, training, resume."""

import json
import os
import signal

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from swmctl.data.episode import Episode
from swmctl.data.store import assemble_shard, new_manifest, save_manifest, write_episode_file
from swmctl.errors import SwmctlError
from swmctl.policies.commands import run_train_policy
from swmctl.policies.config import PolicyConfig, PolicyTrainConfig
from swmctl.policies.diffusion import (ClosedLoopPolicy, DiffusionPolicy, ddim_sample, make_inference_scheduler,
                                       make_train_scheduler)
from swmctl.policies.networks import PolicyNetwork
from swmctl.policies.normalize import MinMaxNormalizer, PolicyNormalization
from swmctl.policies.train import make_batch, train_policy
from swmctl.policies.windows import build_windows, episode_windows, load_policy_data, select_episodes

TASK = "push_red_moon_to_blue_cube"
# A network small enough that a training step takes milliseconds on one core.
TINY = {"image_size": [45, 80], "stem_patch": 2, "encoder_channels": [8, 16], "num_keypoints": 4,
        "obs_feature_dim": 16, "down_dims": [16, 32], "n_groups": 4, "step_embed_dim": 16, "kernel_size": 3}
TINY_RUN = {"batch_size": 8, "noise_samples": 2, "lr": 3e-3, "warmup_steps": 2, "eval_every": 6, "val_episodes": 1,
            "random_shift": 2, "model": TINY}


def synthetic_episode(seed: int, steps: int, task: str = TASK, success: bool = True) -> Episode:
    """A dot moving on a dark 180x320 frame under smooth 2-D actions (peg_xy is its position)."""
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi)
    t = np.arange(steps)
    actions = 0.025 * np.stack([np.cos(phase + 0.3 * t), np.sin(phase + 0.3 * t)], 1).astype(np.float32)
    peg = np.concatenate([[rng.uniform(-0.1, 0.1, 2)], actions]).cumsum(0).astype(np.float32)
    rgb = np.full((steps + 1, 180, 320, 3), 20, np.uint8)
    for i, (x, y) in enumerate(peg):
        r, c = int(90 + y * 300) % 170, int(160 + x * 300) % 310
        rgb[i, r:r + 10, c:c + 10] = (230, 40, 40)
    states = {"peg_xy": peg, "block_xy": np.zeros((steps + 1, 8, 2), np.float32)}
    return Episode(seed=seed, rgb=rgb, actions=actions, states=states,
                   attrs={"env": "langtable", "policy": "expert", "task": task, "success": success})


def write_store(root, episodes):
    """A collection folder written with the store's own writers (staging files packed into a shard)."""
    root.mkdir(parents=True)
    files = []
    for ep in episodes:
        p = root / "staging" / f"ep_{ep.seed:07d}.hdf5"
        write_episode_file(p, ep)
        files.append(p)
    manifest = new_manifest({"env": "langtable", "policy": "expert", "task": TASK})
    packed = assemble_shard(root / "shard_00000.hdf5", files, {"env_name": "langtable"})
    by_seed = {ep.seed: ep for ep in episodes}
    for seed, key in packed:
        manifest["episodes"][str(seed)] = {"file": "shard_00000.hdf5", "demo": key,
                                           "num_steps": by_seed[seed].num_steps,
                                           "success": bool(by_seed[seed].attrs["success"])}
    save_manifest(root, manifest)
    return root


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("policy") / "lt"
    eps = [synthetic_episode(s, 6 + s % 4) for s in range(10)]
    eps.append(synthetic_episode(100, 7, success=False))  # must be skipped
    eps.append(synthetic_episode(101, 7, task="reach_blue_cube"))  # another task: skipped
    return write_store(root, eps)


def tiny_policy(state_dim: int = 2, seed: int = 0) -> DiffusionPolicy:
    torch.manual_seed(seed)
    cfg = PolicyConfig.from_dict({**PolicyConfig().to_dict(), **TINY, "task": TASK, "state_keys": ["peg_xy"],
                                  "state_dim": state_dim})
    norm = PolicyNormalization(MinMaxNormalizer((-0.03, -0.03), (0.03, 0.03)),
                               MinMaxNormalizer((-0.5, -0.5), (0.5, 0.5)) if state_dim else None)
    return DiffusionPolicy(PolicyNetwork(cfg), norm)


# --- schedulers ---------------------------------------------------------------------------------
def test_ddpm_add_noise_then_the_true_noise_recovers_the_chunk():
    cfg = PolicyConfig()
    sched = make_train_scheduler(cfg)
    g = torch.Generator().manual_seed(0)
    x0 = torch.rand((3, 16, 2), generator=g) * 2 - 1
    eps = torch.randn((3, 16, 2), generator=g)
    for t in (0, 1, 10, 50, 99):
        xt = sched.add_noise(x0, eps, torch.full((3,), t))
        out = sched.step(eps, t, xt, generator=g)
        torch.testing.assert_close(out.pred_original_sample, x0, atol=2e-3, rtol=0)
    # the whole stochastic reverse chain with an oracle noise model ends exactly on the chunk
    sched.set_timesteps(cfg.num_train_timesteps)
    abar = sched.alphas_cumprod
    x = torch.randn((3, 16, 2), generator=g)
    for t in sched.timesteps:
        oracle = (x - abar[t].sqrt() * x0) / (1 - abar[t]).sqrt()
        x = sched.step(oracle, int(t), x, generator=g).prev_sample
    torch.testing.assert_close(x, x0, atol=1e-4, rtol=0)


def test_ddim_with_an_oracle_noise_model_recovers_the_chunk():
    cfg = PolicyConfig()
    sched = make_inference_scheduler(cfg)
    assert len(sched.timesteps) == 10 and int(sched.timesteps[0]) == 99
    g = torch.Generator().manual_seed(1)
    x0 = torch.rand((4, 16, 2), generator=g) * 2 - 1
    abar = sched.alphas_cumprod

    def oracle(x, t):
        return (x - abar[t].sqrt() * x0) / (1 - abar[t]).sqrt()

    out = ddim_sample(oracle, torch.randn((4, 16, 2), generator=g), sched)
    torch.testing.assert_close(out, x0, atol=1e-4, rtol=0)


# --- normalisation --------------------------------------------------------------------------------
def test_normalize_then_unnormalize_is_the_identity_and_bounds_map_to_plus_minus_one(tmp_path):
    data = np.random.default_rng(0).uniform([-0.03, -1.0, 5.0], [0.03, 2.0, 5.0], (200, 3))  # last dim constant
    n = MinMaxNormalizer.fit(data)
    x = torch.from_numpy(data)
    y = n.normalize(x)
    torch.testing.assert_close(n.unnormalize(y), x)
    assert y[:, :2].min(0).values.tolist() == pytest.approx([-1, -1]) and y[:, :2].max(0).values.tolist() == pytest.approx([1, 1])
    lo, hi = torch.tensor([n.low]), torch.tensor([n.high])
    assert n.normalize(lo)[0, :2].tolist() == pytest.approx([-1, -1])
    assert n.normalize(hi)[0, :2].tolist() == pytest.approx([1, 1])
    assert y[:, 2].abs().max() < 1e-9  # a constant dimension maps to 0, not to a division by zero
    norm = PolicyNormalization(n, MinMaxNormalizer.fit(data[:, :2]))
    norm.save(tmp_path)
    back = PolicyNormalization.load(tmp_path)
    assert back == norm


# --- windows --------------------------------------------------------------------------------------
def test_window_indices_pad_at_episode_edges():
    obs, act = episode_windows(5, obs_steps=2, horizon=16)
    assert obs.shape == (5, 2) and act.shape == (5, 16)
    assert obs[0].tolist() == [0, 0]  # the first window repeats the first observation
    assert obs[1].tolist() == [0, 1] and obs[-1].tolist() == [3, 4]
    assert act[0].tolist() == [0, 1, 2, 3, 4] + [4] * 11  # past the end: the last action repeats
    assert act[-1].tolist() == [4] * 16


def test_windows_never_cross_episodes():
    lengths = [3, 0, 5, 1]
    w = build_windows(lengths, obs_steps=2, horizon=16)
    assert len(w) == sum(lengths)
    frame_start = np.cumsum([0] + [n + 1 for n in lengths])
    act_start = np.cumsum([0] + lengths)
    for o, a, e in zip(w.obs, w.act, w.episode):
        assert lengths[e] > 0
        assert frame_start[e] <= o.min() and o.max() < frame_start[e] + lengths[e]  # never the last frame
        assert act_start[e] <= a.min() and a.max() < act_start[e + 1]


def test_loaded_windows_repeat_the_first_frame_and_the_last_action(store):
    world, keys = select_episodes([store], TASK)
    assert world == "langtable" and [k.seed for k in keys] == list(range(10))  # failures / other tasks skipped
    data = load_policy_data(keys[:3], (45, 80), ("peg_xy",), 2, 16)
    norm = PolicyNormalization(MinMaxNormalizer.fit(data.actions), MinMaxNormalizer.fit(data.states))
    first = np.flatnonzero(data.windows.episode == 1)
    frames, states, actions = make_batch(data, first, norm, True, torch.device("cpu"))
    torch.testing.assert_close(frames[0, 0], frames[0, 1])  # padded with the first observation
    torch.testing.assert_close(states[0, 0], states[0, 1])
    assert not torch.equal(frames[1, 0], frames[1, 1])
    ep = synthetic_episode(1, 7)
    raw = norm.action.unnormalize(actions[-1].double()).numpy()
    np.testing.assert_allclose(raw, np.repeat(ep.actions[-1:], 16, 0), atol=1e-6)  # padded with the last action
    np.testing.assert_allclose(norm.action.unnormalize(actions[0].double()).numpy()[:7], ep.actions, atol=1e-6)


# --- the policy -----------------------------------------------------------------------------------
def test_save_load_gives_identical_actions_for_a_fixed_seed(tmp_path):
    policy = tiny_policy()
    ep = synthetic_episode(3, 5)
    frames, states = ep.rgb[:2], ep.states["peg_xy"][:2]
    a = policy.sample(frames, states, n=4, generator=torch.Generator().manual_seed(7))
    assert a.shape == (4, 16, 2) and a.dtype == np.float32 and np.abs(a).max() <= 0.03
    assert np.array_equal(a, policy.sample(frames, states, n=4, generator=torch.Generator().manual_seed(7)))
    assert not np.array_equal(a, policy.sample(frames, states, n=4, generator=torch.Generator().manual_seed(8)))
    policy.save(tmp_path / "ck", card={"note": "test"})
    assert {p.name for p in (tmp_path / "ck").iterdir()} == {"config.json", "model.safetensors", "normalization.json",
                                                             "README.md"}
    loaded = DiffusionPolicy.load(tmp_path / "ck")
    assert np.array_equal(a, loaded.sample(frames, states, n=4, generator=torch.Generator().manual_seed(7)))
    assert "note: test" in (tmp_path / "ck" / "README.md").read_text()
    policy.save(tmp_path / "ck")  # overwriting a checkpoint leaves no temp folders behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck"]
    # states as per-step mappings (an env's info dicts) give the same chunks
    infos = [{"peg_xy": s} for s in states]
    assert np.array_equal(a, loaded.sample(frames, infos, n=4, generator=torch.Generator().manual_seed(7)))
    stacked = {"peg_xy": states, "block_xy": np.zeros((2, 8, 2))}  # per-key arrays over the two steps
    assert np.array_equal(a, loaded.sample(frames, stacked, n=4, generator=torch.Generator().manual_seed(7)))


def test_closed_loop_helper_keeps_the_last_two_observations():
    policy = tiny_policy()
    ep = synthetic_episode(4, 6)
    runner = ClosedLoopPolicy(policy)
    runner.reset(ep.rgb[0], {"peg_xy": ep.states["peg_xy"][0]})

    def g():
        return torch.Generator().manual_seed(3)

    # just after reset, the history is the first observation twice (as at the start of training windows)
    start = policy.sample(np.stack([ep.rgb[0]] * 2), np.stack([ep.states["peg_xy"][0]] * 2), n=2, generator=g())
    assert np.array_equal(runner.propose(n=2, generator=g()), start)
    for t in range(1, 4):
        runner.observe(ep.rgb[t], {"peg_xy": ep.states["peg_xy"][t]})
    got = runner.propose(ep.rgb[4], {"peg_xy": ep.states["peg_xy"][4]}, n=2, generator=g())
    assert np.array_equal(got, policy.sample(ep.rgb[3:5], ep.states["peg_xy"][3:5], n=2, generator=g()))
    runner.reset()
    with pytest.raises(SwmctlError, match="no observation yet"):
        runner.propose(n=1)


def test_sample_validates_its_inputs(tmp_path):
    policy = tiny_policy()
    with pytest.raises(SwmctlError, match="obs_frames must be uint8"):
        policy.sample(np.zeros((2, 90, 160, 3), np.uint8), np.zeros((2, 2)))
    with pytest.raises(SwmctlError, match="low-dim state"):
        policy.sample(np.zeros((2, 180, 320, 3), np.uint8))
    with pytest.raises(SwmctlError, match="obs_state must hold 2 steps of 2 values"):
        policy.sample(np.zeros((2, 180, 320, 3), np.uint8), np.zeros((3, 2)))
    with pytest.raises(SwmctlError, match="lacks peg_xy"):
        policy.sample(np.zeros((2, 180, 320, 3), np.uint8), {"gripper_pos": np.zeros(3)})
    with pytest.raises(SwmctlError, match="not a swmctl diffusion-policy checkpoint"):
        DiffusionPolicy.load(tmp_path)


# --- training ------------------------------------------------------------------------------------
def test_tiny_training_lowers_the_loss_and_resumes_exactly(store, tmp_path):
    logs = []
    summary = train_policy([store], TASK, tmp_path / "a", TINY_RUN, max_steps=12, progress=False, on_log=logs.append)
    assert summary["step"] == 12 and summary["episodes"] == 9 and summary["val_episodes"] == 1
    assert summary["parameters"] > 0 and summary["samples_per_s"] > 0
    losses = [r["loss"] for r in logs if "val_loss" not in r]
    assert np.mean(losses[-3:]) < np.mean(losses[:3]), losses
    for ck in ("best", "last"):
        assert (tmp_path / "a" / ck / "model.safetensors").is_file()
    lines = [json.loads(x) for x in (tmp_path / "a" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in lines] == [6, 12] and all("val_loss" in r for r in lines)
    assert "task: push_red_moon_to_blue_cube" in (tmp_path / "a" / "config.yaml").read_text()

    # the same run, stopped by Ctrl-C after step 4 and re-run: it continues where it stopped ...
    def interrupt(r):
        if r["step"] == 4:
            os.kill(os.getpid(), signal.SIGINT)

    first = train_policy([store], TASK, tmp_path / "b", TINY_RUN, max_steps=12, progress=False, on_log=interrupt)
    assert first["interrupted"] and first["step"] == 4
    more = []
    second = train_policy([store], TASK, tmp_path / "b", TINY_RUN, max_steps=12, progress=False, on_log=more.append)
    assert more[0]["step"] == 5 and second["step"] == 12 and not second["interrupted"]
    # ... and ends with exactly the weights of the uninterrupted run (optimizer, EMA and RNG restored)
    for name in ("model.safetensors", "online.safetensors"):
        a, b = load_file(tmp_path / "a" / "last" / name), load_file(tmp_path / "b" / "last" / name)
        assert a.keys() == b.keys()
        for k in a:
            torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-6)

    policy = DiffusionPolicy.load(tmp_path / "b" / "best")
    ep = synthetic_episode(0, 6)
    chunk = policy.sample(ep.rgb[:2], ep.states["peg_xy"][:2], n=3, generator=torch.Generator().manual_seed(0))
    assert chunk.shape == (3, 16, 2) and np.all(np.abs(chunk) <= 0.03)
    with pytest.raises(SwmctlError, match="already holds a policy run"):
        train_policy([store], TASK, tmp_path / "b", TINY_RUN, max_steps=14, progress=False, resume=False)


def test_resume_accepts_the_same_data_named_through_a_symlink(store, tmp_path):
    train_policy([store], TASK, tmp_path / "run", TINY_RUN, max_steps=6, progress=False)
    link = tmp_path / "data_link"
    link.symlink_to(store, target_is_directory=True)
    resumed = train_policy([str(link)], TASK, tmp_path / "run", TINY_RUN, max_steps=8, progress=False)
    assert resumed["step"] == 8 and resumed["val_episodes"] == 1


def test_input_errors_are_one_line(store, tmp_path):
    cases = [
        (lambda: train_policy([tmp_path / "missing"], TASK, tmp_path / "o", TINY_RUN, progress=False),
         "no such collection folder"),
        (lambda: train_policy([store], "reach_green_star", tmp_path / "o", TINY_RUN, progress=False),
         "no successful episodes of task 'reach_green_star'"),
        (lambda: train_policy([store], TASK, tmp_path / "o", {"learning_rate": 1}, progress=False),
         "unknown config option"),
        (lambda: train_policy([store], TASK, tmp_path / "o", {"model": {"depth": 3}}, progress=False),
         "unknown model option"),
        (lambda: train_policy([store], TASK, tmp_path / "o", {"model": {"action_dim": 3}}, progress=False),
         "come from the data"),
        (lambda: run_train_policy(None, TASK, tmp_path / "o"), "needs --data"),
        (lambda: run_train_policy(store, None, tmp_path / "o"), "needs --task"),
        (lambda: run_train_policy(tmp_path / "missing", TASK, tmp_path / "o"), "no such collection folder"),
    ]
    for fn, msg in cases:
        with pytest.raises(SwmctlError, match=msg) as e:
            fn()
        assert "\n" not in str(e.value)
    p = tmp_path / "cfg.yaml"
    p.write_text("lr: [1, 2\n")
    with pytest.raises(SwmctlError, match="malformed YAML"):
        PolicyTrainConfig.from_yaml(p)
    p.write_text("batch_size: 0\n")
    with pytest.raises(SwmctlError, match="batch_size"):
        PolicyTrainConfig.from_yaml(p)
    assert PolicyTrainConfig.from_yaml(None, {"max_steps": 5, "seed": None}).max_steps == 5
    assert not (tmp_path / "o").exists()  # nothing is written before the inputs check out


def test_auxiliary_state_targets_train_the_encoder_and_are_checked(store, tmp_path):
    # peg_xy is where the dot is drawn, so the encoder can learn to read it from the pixels
    run = {**TINY_RUN, "use_state": False, "aux_state_keys": ["peg_xy"], "aux_weight": 1.0, "lr": 1e-2}
    logs = []
    summary = train_policy([store], TASK, tmp_path / "aux", run, max_steps=36, progress=False, on_log=logs.append)
    aux = [r["aux_loss"] for r in logs if "aux_loss" in r]
    assert len(aux) == 36 and np.mean(aux[-6:]) < np.mean(aux[:6]), aux
    assert summary["val_aux_error"] is not None and np.isfinite(summary["val_aux_error"])
    evals = [json.loads(x) for x in (tmp_path / "aux" / "log.jsonl").read_text().splitlines()]
    assert all("val_aux_error" in r for r in evals)
    policy = DiffusionPolicy.load(tmp_path / "aux" / "last")
    assert policy.config.aux_state_keys == ("peg_xy",) and policy.config.aux_dim == 2
    assert policy.network.aux_head is not None
    assert "auxiliary prediction of peg_xy" in (tmp_path / "aux" / "last" / "README.md").read_text()
    ep = synthetic_episode(0, 6)
    chunk = policy.sample(ep.rgb[:2], None, n=2, generator=torch.Generator().manual_seed(0))
    assert chunk.shape == (2, 16, 2)  # acting never needs the auxiliary state
    # a resume must keep the targets it was trained with; unknown states and bad weights are one line
    cases = [
        (lambda: train_policy([store], TASK, tmp_path / "aux", {**run, "aux_state_keys": ["block_xy"]},
                              max_steps=40, progress=False), "trained with aux_state_keys"),
        (lambda: train_policy([store], TASK, tmp_path / "o", {**run, "aux_state_keys": ["block_yaw"]},
                              max_steps=2, progress=False), "episode has no state 'block_yaw'"),
        (lambda: train_policy([store], TASK, tmp_path / "o", {**run, "aux_weight": 0}, progress=False),
         "aux_weight must be a positive number"),
    ]
    for fn, msg in cases:
        with pytest.raises(SwmctlError, match=msg) as e:
            fn()
        assert "\n" not in str(e.value)



def test_init_from_starts_at_the_checkpoint_with_its_normalisation_and_a_fresh_schedule(store, tmp_path):
    train_policy([store], TASK, tmp_path / "first", TINY_RUN, max_steps=6, progress=False)
    first = DiffusionPolicy.load(tmp_path / "first" / "last")
    # another network size in the config is refused: the network is the checkpoint's
    with pytest.raises(SwmctlError, match="leave out model options") as e:
        train_policy([store], TASK, tmp_path / "o", {**TINY_RUN, "init_from": str(tmp_path / "first")},
                     progress=False)
    assert "\n" not in str(e.value)
    run = {k: v for k, v in TINY_RUN.items() if k != "model"}
    # new data whose actions span half the range: the checkpoint's normalisation is kept all the same
    eps = [synthetic_episode(s, 6 + s % 4) for s in range(20, 30)]
    for ep in eps:
        ep.actions[:] = 0.5 * ep.actions
    new_data = write_store(tmp_path / "half", eps)
    logs = []
    summary = train_policy([new_data], TASK, tmp_path / "ft", {**run, "init_from": str(tmp_path / "first"),
                                                                "lr": 1e-9},
                           max_steps=6, progress=False, on_log=logs.append)
    # a fresh run (step 1 onwards, warm-up from the start) whose held-out split is the seed's
    assert logs[0]["step"] == 1 and logs[0]["lr"] < run["lr"] and summary["val_episodes"] == 1
    ft = DiffusionPolicy.load(tmp_path / "ft" / "last")
    assert ft.config.to_dict() == first.config.to_dict()
    assert ft.normalization.action == first.normalization.action
    assert MinMaxNormalizer.fit(np.concatenate([ep.actions for ep in eps])) != first.normalization.action
    # at a vanishing learning rate the weights stay the checkpoint's (a random start would not)
    a, b = first.network.state_dict(), ft.network.state_dict()
    assert all(torch.allclose(a[k], b[k], atol=1e-5) for k in a)
    assert "fine-tuned from" in (tmp_path / "ft" / "last" / "README.md").read_text()
    assert "init_from" in (tmp_path / "ft" / "config.yaml").read_text()
    # the checkpoint must be for the same task and auxiliary targets; a wrong path is one line
    cases = [
        ({**run, "init_from": str(tmp_path / "missing")}, TASK, "no such policy folder"),
        ({**run, "init_from": str(tmp_path / "first"), "aux_state_keys": ["peg_xy"]}, TASK,
         "trained with aux_state_keys"),
    ]
    for cfg, task, msg in cases:
        with pytest.raises(SwmctlError, match=msg) as e:
            train_policy([store], task, tmp_path / "o2", cfg, max_steps=2, progress=False)
        assert "\n" not in str(e.value)
    with pytest.raises(SwmctlError, match="no such policy folder"):
        run_train_policy(store, TASK, tmp_path / "o3", init_from=tmp_path / "missing")
    assert not (tmp_path / "o3").exists()
    # the same from the YAML: nothing is written either
    yaml = tmp_path / "init.yaml"
    yaml.write_text(f"init_from: {tmp_path / 'missing'}\n")
    with pytest.raises(SwmctlError, match="no such policy folder"):
        run_train_policy(store, TASK, tmp_path / "o4", config=yaml)
    assert not (tmp_path / "o4").exists()

# --- the frozen world-model encoder -------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_swm(tmp_path_factory):
    """An untrained embedded world model at the tiny policy's image size (its encoder is what is copied)."""
    from swmctl.model.actions import ActionStats
    from swmctl.model.swm import SemanticWorldModel

    torch.manual_seed(1)
    m = SemanticWorldModel.build(["is the red moon touching the blue cube?"], ActionStats.from_bounds(-0.03, 0.03, dim=2),
                                 "langtable", (180, 320), image_size=(45, 80), max_actions=16, d_model=16,
                                 conv_channels=16, head_hidden=16)
    path = tmp_path_factory.mktemp("swm") / "tiny"
    m.save(path, {"note": "untrained, for tests"})
    return path


def swm_run(swm_path, **model):
    return {**TINY_RUN, "swm_encoder": str(swm_path),
            "model": {**TINY, "encoder": "swm_features", "head_channels": 8, **model}}


def test_swm_feature_encoder_trains_its_head_on_precomputed_features_and_keeps_the_copy_frozen(store, tiny_swm,
                                                                                               tmp_path):
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.policies.train import precompute_features

    logs = []
    summary = train_policy([store], TASK, tmp_path / "f", swm_run(tiny_swm), max_steps=12, progress=False,
                           on_log=logs.append)
    losses = [r["loss"] for r in logs if "val_loss" not in r]
    assert summary["step"] == 12 and np.mean(losses[-3:]) < np.mean(losses[:3]), losses
    policy = DiffusionPolicy.load(tmp_path / "f" / "last")
    assert policy.config.encoder == "swm_features" and policy.config.feature_channels == 16
    card = (tmp_path / "f" / "last" / "README.md").read_text()
    assert "the frozen image encoder of a world model (16 channels" in card and "frozen image encoder of" in card
    # the copied encoder is the world model's, unchanged by training (frozen), in the EMA weights too
    swm_enc = SemanticWorldModel.load(tiny_swm).network.image_encoder.state_dict()
    for k, v in policy.network.encoder.features.state_dict().items():
        torch.testing.assert_close(v, swm_enc[k], rtol=0, atol=0)
    # acting computes the features on the fly: the same conditioning as from the precomputed ones
    data = load_policy_data(select_episodes([store], TASK)[1][:2], (45, 80), ["peg_xy"], 2, 16)
    norm = policy.normalization
    feats = precompute_features(policy.network, data.frames, torch.device("cpu"))
    idx = np.arange(4)
    frames, states, _ = make_batch(data, idx, norm, True, torch.device("cpu"))
    maps, _, _ = make_batch(data, idx, norm, True, torch.device("cpu"), features=feats)
    with torch.no_grad():
        live = policy.network.encode(frames, states)
        cached = policy.network.encode_with_aux(maps, states, features=True)[0]
    torch.testing.assert_close(live, cached, rtol=1e-2, atol=1e-2)  # float16 cache
    ep = synthetic_episode(0, 6)
    chunk = policy.sample(ep.rgb[:2], ep.states["peg_xy"][:2], n=2, generator=torch.Generator().manual_seed(0))
    assert chunk.shape == (2, 16, 2) and np.all(np.abs(chunk) <= 0.03)
    # a resume keeps going from its own copy (no world model needed to name it again)
    more = train_policy([store], TASK, tmp_path / "f", swm_run(tiny_swm), max_steps=14, progress=False)
    assert more["step"] == 14


def test_swm_feature_encoder_inputs_are_checked(store, tiny_swm, tmp_path):
    with pytest.raises(SwmctlError, match="go together"):
        train_policy([store], TASK, tmp_path / "a", {**TINY_RUN, "model": {**TINY, "encoder": "swm_features"}},
                     max_steps=1, progress=False)
    with pytest.raises(SwmctlError, match="go together"):
        train_policy([store], TASK, tmp_path / "b", {**TINY_RUN, "swm_encoder": str(tiny_swm)}, max_steps=1,
                     progress=False)
    with pytest.raises(SwmctlError, match="does not exist"):
        train_policy([store], TASK, tmp_path / "c", swm_run(tmp_path / "nowhere"), max_steps=1, progress=False)
    with pytest.raises(SwmctlError, match="reads"):
        train_policy([store], TASK, tmp_path / "d", swm_run(tiny_swm, image_size=[90, 160]), max_steps=1,
                     progress=False)
    with pytest.raises(SwmctlError, match="encoder must be one of"):
        PolicyConfig.from_dict({"encoder": "vit"}).check()
    # a config without it writes what it wrote before (the policy table's finished cells keep their keys)
    from swmctl.policies.config import PolicyTrainConfig

    assert "swm_encoder" not in PolicyTrainConfig().to_dict()
    assert PolicyTrainConfig.from_dict(swm_run(tiny_swm)).to_dict()["swm_encoder"] == str(tiny_swm)
