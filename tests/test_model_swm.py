"""SemanticWorldModel: checkpoints, input validation, batched scoring = one-by-one scoring."""

import numpy as np
import pytest
import torch

from swmctl.errors import SwmctlError
from swmctl.model.actions import ActionStats
from swmctl.model.swm import SemanticWorldModel

QS = ["Is the red moon touching the blue cube?", "Is the robotic peg left of the red moon?"]


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    m = SemanticWorldModel.build(QS, ActionStats.from_bounds(-0.03, 0.03, dim=2), "langtable", (180, 320),
                                 image_size=(90, 160), max_actions=16, d_model=32, conv_channels=32, head_hidden=64)
    m.network.eval()
    return m


@pytest.fixture(scope="module")
def image():
    return np.random.default_rng(0).integers(0, 255, (180, 320, 3), dtype=np.uint8)


def test_save_load_roundtrip_gives_identical_scores(model, image, tmp_path):
    acts = np.random.default_rng(1).uniform(-0.03, 0.03, (6, 2)).astype(np.float32)
    p = model.prob_yes(image, acts, QS)
    model.save(tmp_path / "ck", {"steps": 0})
    model.save(tmp_path / "ck", {"steps": 1})  # overwriting an existing checkpoint is atomic too
    loaded = SemanticWorldModel.load(tmp_path / "ck")
    assert np.array_equal(p, loaded.prob_yes(image, acts, QS))
    assert "steps: 1" in (tmp_path / "ck" / "README.md").read_text()
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".")]


def test_batched_scoring_equals_one_call_per_candidate_and_prefix(model, image):
    cand = torch.from_numpy(np.random.default_rng(2).uniform(-0.03, 0.03, (5, 8, 2)).astype(np.float32))
    with torch.no_grad():
        batched = model.score(image, cand, QS, prefix_lengths=[0, 4, 8])
    for n in range(5):
        for j, plen in enumerate([0, 4, 8]):
            one = model.prob_yes(image, cand[n, :plen].numpy(), QS)
            assert np.allclose(batched[n, j].numpy(), one, atol=1e-5)


def test_log_odds_are_the_scores_in_log_space(model, image):
    cand = torch.from_numpy(np.random.default_rng(3).uniform(-0.03, 0.03, (4, 8, 2)).astype(np.float32))
    p = model.score(image, cand, QS, [0, 4, 8])
    z = model.score_logodds(image, cand, QS, [0, 4, 8])
    assert z.shape == p.shape == (4, 3, 2)
    torch.testing.assert_close(torch.sigmoid(z), p, atol=1e-6, rtol=1e-5)
    # both answers' log-probabilities from z sum (in probability) to one
    torch.testing.assert_close(torch.nn.functional.logsigmoid(z).exp() + torch.nn.functional.logsigmoid(-z).exp(),
                               torch.ones_like(z))


def test_gradients_reach_the_actions(model, image):
    cand = torch.full((3, 8, 2), 0.01, requires_grad=True)
    model.score(image, cand, QS[:1], prefix_lengths=[4]).sum().backward()
    assert cand.grad[:, :4].abs().sum() > 0
    assert torch.all(cand.grad[:, 4:] == 0)  # actions after the only prefix cannot matter


@pytest.mark.parametrize("bad_image, actions, msg", [
    (np.zeros((224, 224, 3), np.uint8), np.zeros((4, 2)), "expects 180x320"),
    (np.zeros((180, 320, 3), np.float32), np.zeros((4, 2)), "uint8"),
    (None, np.zeros((4, 3)), "shape"),
    (None, np.full((4, 2), np.nan), "NaN"),
    (None, np.zeros((40, 2)), "at most"),
])
def test_bad_inputs_raise_one_clear_error(model, image, bad_image, actions, msg):
    with pytest.raises(SwmctlError, match=msg):
        model.prob_yes(image if bad_image is None else bad_image, actions, QS)


def test_not_a_checkpoint(tmp_path):
    with pytest.raises(SwmctlError, match="not a swmctl world-model checkpoint"):
        SemanticWorldModel.load(tmp_path)
