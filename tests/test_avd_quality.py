"""benchmarks/avd_quality.py: PSNR / SSIM of AVD's frames and the world model's accuracy on them."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from swmctl.avd.config import AVDConfig
from swmctl.avd.model import AVDModel
from swmctl.data.collect import collect
from swmctl.data.saqa.generate import SaqaOptions, make_saqa
from swmctl.data.saqa.splits import make_rule
from swmctl.envs import CollectConfig
from swmctl.model.actions import ActionStats
from swmctl.model.swm import SemanticWorldModel

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import avd_quality  # noqa: E402


def test_ssim_is_one_for_equal_frames_and_lower_for_noise():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (2, 24, 40, 3), dtype=np.uint8)
    assert avd_quality.ssim(a, a) == pytest.approx(1.0)
    def noisy(scale):
        return np.clip(a.astype(int) + rng.integers(-scale, scale + 1, a.shape), 0, 255).astype(np.uint8)

    assert 1.0 > avd_quality.ssim(noisy(20), a) > avd_quality.ssim(noisy(120), a)
    assert abs(avd_quality.ssim(rng.integers(0, 256, a.shape, dtype=np.uint8), a)) < 0.1


def test_moving_pixel_psnr_counts_only_the_pixels_that_changed():
    start = np.zeros((2, 4, 6, 3), np.uint8)
    after = start.copy()
    after[0, 1, 2] = 200  # one pixel moved in the first frame, none in the second
    mask = avd_quality.moving_pixels(start, after)
    assert mask.sum() == 1 and mask[0, 1, 2]
    pred = after.copy()
    pred[1] = 50  # wrong only where nothing moved: invisible to the moving-pixel PSNR
    assert avd_quality.masked_psnr(pred, after, mask) == pytest.approx(10 * np.log10(255 ** 2 / 1e-10))  # exact there
    assert avd_quality.masked_psnr(start, after, mask) == pytest.approx(10 * np.log10(255 ** 2 / 200 ** 2))
    assert np.isnan(avd_quality.masked_psnr(start, after, np.zeros_like(mask)))


def test_benchmark_reports_quality_and_accuracies(tmp_path, capsys):
    collect(CollectConfig(env="langtable", policy="play", max_steps=12), [0, 1], tmp_path / "play")
    make_saqa([tmp_path / "play"], tmp_path / "saqa", SaqaOptions(horizons=4, max_horizon=6, seed=0), make_rule("1"))
    torch.manual_seed(0)
    AVDModel.build(AVDConfig.from_dict({**AVDConfig().to_dict(), "chunk": 4, "channels": [8, 8, 16], "blocks": 1,
                                        "groups": 4, "embed_dim": 16})).save(tmp_path / "avd")
    stats = ActionStats.from_bounds(-0.03, 0.03, dim=2)
    SemanticWorldModel.build(["Is the red moon touching the blue cube?"], stats, "langtable", (180, 320),
                             d_model=32, conv_channels=32, head_hidden=64, image_size=(45, 80)).save(tmp_path / "swm")
    rc = avd_quality.main(["--avd", str(tmp_path / "avd"), "--model", str(tmp_path / "swm"), "--saqa",
                           str(tmp_path / "saqa"), "--frames", "3", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 3 and out["questions"] >= 3 and out["chunk"] == 4
    assert 0 < out["psnr_avd"] < out["psnr_copy"]  # an untrained AVD is worse than copying frame t
    assert -1 <= out["ssim_avd"] < out["ssim_copy"] <= 1
    for k in ("swm_accuracy_true_frame", "swm_accuracy_avd_frame", "swm_accuracy_start_frame_with_actions",
              "swm_accuracy_copy_frame", "moving_pixel_fraction"):
        assert 0 <= out[k] <= 1
    assert avd_quality.main(["--avd", str(tmp_path / "nope"), "--model", str(tmp_path / "swm"),
                             "--saqa", str(tmp_path / "saqa")]) == 2
