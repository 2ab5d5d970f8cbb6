"""AVD baseline: oracle denoising, persistence, training, the avd planner's value, input errors."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from test_policy_diffusion import synthetic_episode, write_store

from swmctl.avd.config import AVDConfig, AVDTrainConfig
from swmctl.avd.model import AVDModel, to_uint8, to_unit
from swmctl.avd.train import train_avd
from swmctl.errors import SwmctlError
from swmctl.model.actions import ActionStats
from swmctl.planning.avd import AVDPlanner, AVDValue, eval_settings
from swmctl.planning.base import get_planner
from swmctl.planning.spec import load_task_spec
from swmctl.planning.value import ValueFunction

TINY_AVD = {"chunk": 4, "channels": [8, 8, 16], "blocks": 1, "groups": 4, "embed_dim": 16, "num_inference_steps": 3}
TINY_RUN = {"batch_size": 4, "warmup_steps": 2, "eval_every": 5, "val_episodes": 1, "psnr_pairs": 2, "lr": 3e-3,
            "model": TINY_AVD}


def tiny_avd(seed: int = 0) -> AVDModel:
    torch.manual_seed(seed)
    return AVDModel.build(AVDConfig.from_dict({**AVDConfig().to_dict(), **TINY_AVD}))


class StubSWM:
    """Answers depend on the image only (its mean red and green), as a zero-horizon SWM's do."""

    action_stats = ActionStats.from_bounds(-0.03, 0.03, dim=2)

    def __init__(self):
        self.images = []

    def encode_image(self, image):
        return torch.zeros(1, 4)

    def score(self, image, candidates, questions, prefix_lengths=None, image_features=None):
        n, pre = len(candidates), len(prefix_lengths or [candidates.shape[1]])
        if image is not None:
            self.images.append(np.array(image))
            r, g = (np.asarray(image, np.float64)[..., :2].mean((0, 1)) / 255.0)
        else:
            r, g = 0.5, 0.5
        p = torch.tensor([[r, g, 0.3][: len(questions)]], dtype=torch.float32)
        return p.expand(n * pre, -1).reshape(n, pre, len(questions))


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("avd") / "lt"
    return write_store(root, [synthetic_episode(s, 8 + s % 3) for s in range(10)])


def oracle_output(kind: str, x: torch.Tensor, d0: torch.Tensor, abar: torch.Tensor) -> torch.Tensor:
    """What a perfect network outputs for the noisy ``x`` of the clean ``d0`` at ``abar``."""
    eps = (x - abar.sqrt() * d0) / (1 - abar).sqrt()
    return {"epsilon": eps, "sample": d0, "v_prediction": abar.sqrt() * eps - (1 - abar).sqrt() * d0}[kind]


@pytest.mark.parametrize("target,gain", [("residual", 1.0), ("residual", 16.0), ("frame", 1.0)])
@pytest.mark.parametrize("kind", ["v_prediction", "epsilon", "sample"])
def test_oracle_noise_model_gives_back_the_frame(target, gain, kind):
    torch.manual_seed(0)
    model = AVDModel.build(AVDConfig.from_dict({**AVDConfig().to_dict(), **TINY_AVD, "target": target,
                                                "prediction_type": kind, "residual_gain": gain}))
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (1, 48, 80, 3), dtype=np.uint8)
    context = to_unit(torch.from_numpy(rng.integers(0, 256, (1, 48, 80, 3), dtype=np.uint8)))
    x0 = to_unit(torch.from_numpy(frame))
    d0 = model.to_target(context, x0)  # what is diffused: the change from the context, or the frame
    # the residual is amplified by the gain, and the sampler's clipping range with it
    torch.testing.assert_close(d0, (x0 - context) / 2 * gain if target == "residual" else x0, atol=0, rtol=0)
    assert model.inference_scheduler.config.clip_sample_range == (gain if target == "residual" else 1.0)
    abar = model.inference_scheduler.alphas_cumprod
    out = model.denoise(context, torch.zeros(1, 4, 2), torch.Generator().manual_seed(1),
                        model_fn=lambda x, t: oracle_output(kind, x, d0, abar[t]))
    torch.testing.assert_close(out, x0, atol=1e-4, rtol=0)
    np.testing.assert_array_equal(to_uint8(out), frame)
    # one training-scheduler step with the oracle's output predicts x0 at every noise level
    eps = torch.randn(x0.shape, generator=torch.Generator().manual_seed(2))
    for t in (0, 10, 50, 99):
        xt = model.train_scheduler.add_noise(d0, eps, torch.tensor([t]))
        pred = model.train_scheduler.step(oracle_output(kind, xt, d0, abar[t]), t, xt).pred_original_sample
        torch.testing.assert_close(model.from_target(context, pred), x0, atol=4e-3, rtol=0)


def test_the_training_loss_is_zero_for_the_oracle_of_each_prediction_type():
    for kind in ("v_prediction", "epsilon", "sample"):
        torch.manual_seed(0)
        model = AVDModel.build(AVDConfig.from_dict({**AVDConfig().to_dict(), **TINY_AVD, "prediction_type": kind}))
        rng = np.random.default_rng(1)
        ctx, tgt = (to_unit(torch.from_numpy(rng.integers(0, 256, (3, 48, 80, 3), dtype=np.uint8))) for _ in range(2))
        d0 = model.to_target(ctx, tgt)
        seen = {}

        def network(noisy, t, context, actions):  # the oracle, from the same noise the loss drew
            seen["t"] = t
            return oracle_output(kind, noisy, d0, model.train_scheduler.alphas_cumprod[t].view(-1, 1, 1, 1))

        model.network.forward = network
        loss = model.loss(ctx, tgt, torch.zeros(3, 4, 2), torch.Generator().manual_seed(0))
        assert float(loss) < 1e-8, kind
        assert 0 <= int(seen["t"].min()) and int(seen["t"].max()) < 100


def test_residual_model_that_predicts_no_change_copies_the_frame_and_v1_checkpoints_load_as_frame(tmp_path):
    import json

    model = tiny_avd()
    assert (model.config.target, model.config.prediction_type) == ("residual", "v_prediction")
    context = to_unit(torch.from_numpy(np.random.default_rng(3).integers(0, 256, (2, 48, 80, 3), dtype=np.uint8)))
    abar = model.inference_scheduler.alphas_cumprod
    out = model.denoise(context, torch.zeros(2, 4, 2), torch.Generator().manual_seed(0),
                        model_fn=lambda x, t: oracle_output("v_prediction", x, torch.zeros_like(x), abar[t]))
    torch.testing.assert_close(out, context, atol=1e-4, rtol=0)
    model.save(tmp_path / "m")
    meta = json.loads((tmp_path / "m" / "config.json").read_text())
    assert meta["version"] == 2 and meta["target"] == "residual" and meta["prediction_type"] == "v_prediction"
    del meta["residual_gain"]  # a version-2 checkpoint written before the gain existed: gain 1
    (tmp_path / "m" / "config.json").write_text(json.dumps(meta))
    assert AVDModel.load(tmp_path / "m").config.residual_gain == 1.0
    del meta["target"], meta["prediction_type"]
    meta["version"] = 1  # a checkpoint written before the fields existed diffused the frame, epsilon
    (tmp_path / "m" / "config.json").write_text(json.dumps(meta))
    back = AVDModel.load(tmp_path / "m").config
    assert (back.target, back.prediction_type) == ("frame", "epsilon")
    for bad, match in (({"target": "flow"}, "target must be one of"), ({"prediction_type": "x"}, "prediction_type"),
                       ({"residual_gain": 0}, "residual_gain must be in"), ({"residual_gain": "2"}, "residual_gain must be in")):
        with pytest.raises(SwmctlError, match=match):
            AVDConfig.from_dict({**AVDConfig().to_dict(), **bad}).check()


def test_save_load_gives_identical_predictions(tmp_path):
    model = tiny_avd(seed=4)
    model.save(tmp_path / "m")
    back = AVDModel.load(tmp_path / "m")
    frame = synthetic_episode(0, 4).rgb[0]
    acts = torch.rand((3, 4, 2), generator=torch.Generator().manual_seed(0)) * 0.06 - 0.03
    a = model.predict(frame, acts, torch.Generator().manual_seed(5), camera_size=True)
    b = back.predict(frame, acts, torch.Generator().manual_seed(5), camera_size=True)
    assert a.shape == (3, 180, 320, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert model.predict(frame, acts, torch.Generator().manual_seed(5)).shape == (3, 48, 80, 3)


def test_tiny_training_lowers_the_loss_and_resumes(store, tmp_path):
    logs = []
    s = train_avd([str(store)], tmp_path / "run", {**TINY_RUN, "max_steps": 30, "eval_every": 15}, progress=False,
                  on_log=logs.append)
    assert s["step"] == 30 and s["pairs"] > 0
    assert np.mean([r["loss"] for r in logs[-5:]]) < np.mean([r["loss"] for r in logs[:5]])
    rec = s["last_record"]
    assert np.isfinite(rec["val_psnr"]) and np.isfinite(rec["val_psnr_copy"])
    s2 = train_avd([str(store)], tmp_path / "run", {**TINY_RUN, "max_steps": 32}, progress=False)
    assert s2["step"] == 32
    assert AVDModel.load(tmp_path / "run" / "last").config.chunk == 4


def test_avd_value_is_the_swm_zero_horizon_score_on_the_predicted_frame():
    avd, swm = tiny_avd(), StubSWM()
    goal = load_task_spec("langtable", "reach_blue_cube").subgoals[0]
    image = synthetic_episode(1, 4).rgb[0]
    value = AVDValue(avd, swm, image, goal, horizon=4, seed=11, objective="prob")
    log_value = AVDValue(avd, swm, image, goal, horizon=4, seed=11)  # the default: sum of W log p
    acts = torch.rand((5, 4, 2), generator=torch.Generator().manual_seed(0)) * 0.06 - 0.03
    v, lv = value(acts), log_value(acts)
    frames = avd.predict(image, acts, torch.Generator().manual_seed(11), camera_size=True)
    assert frames.shape == (5, 180, 320, 3)
    for f, vi, lvi in zip(frames, v, lv):
        p = swm.score(f, torch.zeros(1, 0, 2), goal.questions, [0])[0, 0]
        desired = torch.where(torch.from_numpy(goal.desired), p, 1 - p)
        w = torch.from_numpy(goal.weights)
        assert float(vi) == pytest.approx(float((desired * w).sum()), rel=1e-6)
        assert float(lvi) == pytest.approx(float((desired.double().log() * w).sum()), rel=1e-4)
    # the SWM saw the predicted frames at the camera's size
    assert all(im.shape == (180, 320, 3) for im in swm.images)
    torch.testing.assert_close(value(acts), v)  # common random numbers: same chunk, same value


@pytest.mark.parametrize("objective", ["prob", "logprob"])
def test_batched_frame_values_equal_one_call_per_frame(objective):
    """A real (tiny) world model scores all predicted frames in one call (frames_logodds); the
    values equal scoring each frame alone through score(), the path a scorer without it takes."""
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.planning.spec import spec_questions

    spec = load_task_spec("langtable", "push_red_moon_to_blue_cube")
    torch.manual_seed(0)
    swm = SemanticWorldModel.build(sorted(set(spec_questions(spec))), ActionStats.from_bounds(-0.03, 0.03, dim=2),
                                   "langtable", (180, 320), image_size=(90, 160), max_actions=16, d_model=32,
                                   conv_channels=32, head_hidden=64)
    swm.network.eval()
    frames = np.stack([synthetic_episode(s, 4).rgb[0] for s in range(5)])
    value = AVDValue(tiny_avd(), swm, frames[0], spec.subgoals[0], horizon=4, seed=0, objective=objective)
    with torch.no_grad():
        batched = value.frame_values(frames)
        one_by_one = torch.tensor([value.frame_value(f) for f in frames])
        z = swm.frames_logodds(frames, spec.subgoals[0].questions)
    assert batched.shape == (5,) and z.shape == (5, len(spec.subgoals[0].questions))
    torch.testing.assert_close(batched, one_by_one, atol=1e-5, rtol=1e-5)
    assert batched.std() > 0  # different frames, different values: the rows read their own frame


def test_avd_planner_plans_in_bounds_and_saves_strips(tmp_path):
    swm = StubSWM()
    goal = load_task_spec("langtable", "reach_blue_cube").subgoals[0]
    image = synthetic_episode(2, 4).rgb[0]
    planner = AVDPlanner(tiny_avd(), iterations=2, samples=4, elites=2, strips_dir=str(tmp_path / "strips"), strips=1)
    value = ValueFunction(swm, image, goal, horizon=4, subchunk=4)
    props = np.full((4, 4, 2), 0.01, np.float32)
    result = planner.plan(value, props, torch.Generator().manual_seed(0))
    assert result.actions.shape == (4, 2) and np.all(np.abs(result.actions) <= 0.03 + 1e-7)
    assert result.model_calls == 4  # the proposal, 2 iterations, the final mean
    assert result.value >= max(result.history) - 1e-9 and result.value_before is not None
    strips = list((tmp_path / "strips").glob("strip_*.png"))
    assert len(strips) == 1
    import imageio.v2 as imageio

    assert imageio.imread(strips[0]).shape == (180, 324 + 320, 3)


def test_eval_takes_the_shipped_avd_of_the_world_unless_told(tmp_path, monkeypatch):
    from swmctl.pretrained import avd_path, shipped

    monkeypatch.setenv("SWMCTL_PRETRAINED", str(tmp_path / "pretrained"))
    assert avd_path("langtable") is None
    with pytest.raises(SwmctlError, match="no AVD baseline is shipped for langtable"):
        eval_settings(None, {}, tmp_path, "langtable")
    tiny_avd().save(tmp_path / "pretrained" / "avd_langtable")
    got = eval_settings(None, {}, tmp_path / "ev", "langtable")
    assert Path(got["avd"]) == tmp_path / "pretrained" / "avd_langtable"
    assert got["strips_dir"] == str(tmp_path / "ev" / "avd_strips")
    assert [(s.kind, s.world) for s in shipped()] == [("AVD baseline", "langtable")]
    tiny_avd().save(tmp_path / "mine")  # --avd wins over the shipped one
    assert Path(eval_settings(tmp_path / "mine", {}, tmp_path, "langtable")["avd"]) == tmp_path / "mine"
    with pytest.raises(SwmctlError, match="no AVD baseline is shipped for ogbench"):
        eval_settings(None, {}, tmp_path, "ogbench")


def test_bad_inputs_are_one_line_errors(tmp_path):
    avd = tiny_avd()
    goal = load_task_spec("langtable", "reach_blue_cube").subgoals[0]
    frame = synthetic_episode(0, 4).rgb[0]
    cases = [
        (lambda: avd.predict(frame[:100], torch.zeros(1, 4, 2)), "camera frames"),
        (lambda: avd.predict(frame, torch.zeros(1, 5, 2)), "shape"),
        (lambda: avd.predict(frame, torch.full((1, 4, 2), float("nan"))), "NaN"),
        (lambda: AVDValue(avd, StubSWM(), frame, goal, horizon=16, seed=0), "predicts after 4"),
        (lambda: get_planner("avd"), "needs an AVD model"),
        (lambda: eval_settings(None, {}, tmp_path), "needs --avd"),
        (lambda: eval_settings(tmp_path, {}, tmp_path), "holds no AVD checkpoint"),
        (lambda: AVDModel.load(tmp_path), "not a swmctl AVD"),
        (lambda: AVDTrainConfig.from_dict({"bogus": 1}), "unknown config"),
        (lambda: AVDTrainConfig.from_dict({"model": {"world": "x"}}), "come from the data"),
        (lambda: AVDConfig.from_dict({**AVDConfig().to_dict(), "image_size": [45, 80]}).check(), "divisible"),
    ]
    for fn, msg in cases:
        with pytest.raises(SwmctlError, match=msg) as e:
            fn()
        assert "\n" not in str(e.value)


def test_train_command_checks_its_budget_and_run_folder_and_resumes_its_own(store, tmp_path):
    import json

    import yaml

    from swmctl.avd.commands import run_train_avd
    from swmctl.utils.lock import FolderLock

    with pytest.raises(SwmctlError, match="--seed"):
        run_train_avd([store], tmp_path / "o", seed=-1)
    idql_run = tmp_path / "idql"
    (idql_run / "last").mkdir(parents=True)
    (idql_run / "last" / "config.json").write_text(json.dumps({"format": "swmctl-idql"}))
    with pytest.raises(SwmctlError, match="holds an IDQL run"):
        run_train_avd([store], idql_run)
    config = tmp_path / "avd.yaml"
    config.write_text(yaml.safe_dump({**TINY_RUN, "max_steps": 2, "eval_every": 2}))
    out = tmp_path / "run"
    assert run_train_avd([store], out, config, progress=False)["step"] == 2
    assert run_train_avd([store], out, config, max_steps=3, progress=False)["step"] == 3
    with FolderLock(out), pytest.raises(SwmctlError, match="is in use by"):
        run_train_avd([store], out, config, max_steps=4, progress=False)


def test_cli_errors_exit_2(tmp_path, monkeypatch, capsys):
    from swmctl.cli import main

    monkeypatch.setenv("SWMCTL_PRETRAINED", str(tmp_path / "none"))  # no shipped world model to fall back on

    for args, msg in ((["train", "--kind", "avd", "--out", str(tmp_path / "o")], "needs --data"),
                      (["train", "--kind", "idql", "--data", str(tmp_path), "--out", str(tmp_path / "o")], "needs --task"),
                      (["eval", "--task", "reach_blue_cube", "--planner", "avd", "--avd", str(tmp_path)],
                       "pass --model")):
        monkeypatch.setattr(sys, "argv", ["swmctl", *args])
        with pytest.raises(SystemExit) as e:
            main()
        assert e.value.code == 2
        out = capsys.readouterr()
        assert msg in " ".join((out.out + out.err).split())


def test_avd_cost_benchmark_times_each_variant_side_by_side(capsys):
    import json

    from repo_scripts import load_repo_script

    bench = load_repo_script("benchmarks/avd_cost.py")
    assert bench.main(["--variants", "8,8,16:1", "8,8,16:2", "--repeats", "1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["ddim_steps"] for r in rows] == [1, 2] and rows[0]["ratio_to_first"] == 1.0
    assert rows[0]["parameters"] == rows[1]["parameters"]  # the step count changes the compute, not the network
    assert all(r["s_per_plan"] == pytest.approx(11 * r["s_per_iteration"], rel=1e-2) for r in rows)
    assert bench.main(["--variants", "8,8:x"]) == 2 and "bad variant" in capsys.readouterr().err
