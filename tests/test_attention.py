"""Attention maps of the embedded model: identical outputs with and without them, shapes,
normalisation, the PNG of 'swmctl ask --attention', and the PaliGemma refusal."""

import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from swmctl.errors import SwmctlError
from swmctl.model.attention import attention_maps, translate
from swmctl.model.swm import SemanticWorldModel
from test_evaluation import frame_png, tiny_model  # noqa: F401  (fixtures)

QS = ["Is the red moon touching the blue cube?", "Is the peg left of the red moon?"]
ACTS = np.random.default_rng(0).uniform(-0.03, 0.03, (6, 2)).astype(np.float32)


@pytest.fixture(scope="module")
def model(tiny_model):
    return SemanticWorldModel.load(tiny_model)


@pytest.fixture(scope="module")
def frame(frame_png):
    return np.asarray(Image.open(frame_png).convert("RGB"))


def _inputs(model, frame):
    ids, am = model.tokenize(QS)
    acts = model.action_stats.normalize(torch.from_numpy(ACTS))[None].expand(len(QS), -1, -1)
    return (model.encode_image(frame), torch.tensor([0, 0]), ids, am, acts, torch.ones(len(QS), len(ACTS), dtype=bool))


@torch.no_grad()
def test_outputs_are_identical_with_and_without_attention(model, frame):
    plain = model.network(*_inputs(model, frame))
    with_att = model.network(*_inputs(model, frame), return_attention=True)
    assert set(with_att) == set(plain) | {"attention"}
    for k, v in plain.items():
        assert torch.equal(v, with_att[k]), k
    att = with_att["attention"]
    h, w = model.encode_image(frame)[0].shape[2:]
    assert att.shape == (len(QS), model.config.n_roles + 1, h, w)
    assert torch.allclose(att.sum((2, 3)), torch.ones(att.shape[:2]), atol=1e-5)
    # the weights are the ones behind the expected positions
    ys = torch.linspace(-1, 1, h).view(h, 1).expand(h, w)
    xs = torch.linspace(-1, 1, w).view(1, w).expand(h, w)
    pos = torch.stack([(att * ys).sum((2, 3)), (att * xs).sum((2, 3))], -1)
    assert torch.allclose(pos, plain["object_now"], atol=1e-5)


def test_maps_of_the_named_objects_and_the_robot(model, frame):
    maps = attention_maps(model, frame, ACTS, QS)
    assert [o.name for o in maps.objects] == ["red moon", "blue cube", "robot (as named)", "robot"]
    assert maps.horizon == len(ACTS)
    for o in maps.objects:
        assert o.now.shape == o.after.shape and o.now.ndim == 2
        assert o.now.sum() == pytest.approx(1.0, abs=1e-5) and o.after.sum() == pytest.approx(1.0, abs=1e-5)
        assert (o.now >= 0).all() and o.pos_now.shape == o.pos_after.shape == (2,)
    with pytest.raises(SwmctlError, match="only available for the embedded model"):
        attention_maps(type("PaliGemmaLike", (), {"backbone": "paligemma"})(), frame, ACTS, QS)


def test_translate_moves_the_expected_position_by_delta():
    m = torch.zeros(1, 21, 41)
    m[0, 8:11, 15:18] = 1 / 9
    moved = translate(m, torch.tensor([[0.2, -0.3]]))
    ys = torch.linspace(-1, 1, 21).view(21, 1)
    xs = torch.linspace(-1, 1, 41).view(1, 41)
    before = torch.stack([(m * ys).sum(), (m * xs).sum()])
    after = torch.stack([(moved * ys).sum(), (moved * xs).sum()]) / moved.sum()
    assert torch.allclose(after - before, torch.tensor([0.2, -0.3]), atol=1e-4)


def test_ask_attention_writes_a_png(tiny_model, frame_png, tmp_path):
    np.save(tmp_path / "a.npy", ACTS)
    out = tmp_path / "att.png"
    r = subprocess.run([sys.executable, "-m", "swmctl", "ask", str(frame_png), *QS, "--actions", str(tmp_path / "a.npy"),
                        "--model", str(tiny_model), "--attention", str(out)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert f"attention maps: {out}" in r.stdout and r.stdout.count("p(yes)=") == 2
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[0] > 200 and img.shape[1] > 2 * img.shape[0]  # four panels side by side, two rows
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 100  # the frame and the maps, not a blank canvas


def test_paligemma_has_no_attention_maps(frame_png, tmp_path):
    from swmctl.model.actions import ActionStats
    from test_model_paligemma import make_base

    base = make_base(tmp_path / "pg", QS)
    SemanticWorldModel.build([], ActionStats.from_bounds(-0.03, 0.03, dim=2), "langtable", (180, 320),
                             base_model=base, max_actions=8).save(tmp_path / "ck")
    r = subprocess.run([sys.executable, "-m", "swmctl", "ask", str(frame_png), QS[0], "--model", str(tmp_path / "ck"),
                        "--attention", str(tmp_path / "att.png")], capture_output=True, text=True, timeout=600)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "attention maps are only available for the embedded model" in lines[0]
    assert not (tmp_path / "att.png").exists()
