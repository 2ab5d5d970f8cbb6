"""The colour prior of the embedded world model: colour words mean their hue (issue 16)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from swmctl.data.collect import collect
from swmctl.data.saqa.generate import SaqaOptions, make_saqa
from swmctl.data.saqa.splits import make_rule
from swmctl.envs import CollectConfig
from swmctl.envs.langtable.blocks import BLOCK_SETS, COLORS, color_of
from swmctl.errors import SwmctlError
from swmctl.model import colour_prior as cp
from swmctl.model.actions import ActionStats
from swmctl.model.batching import EpisodeCache
from swmctl.model.swm import SemanticWorldModel
from swmctl.model.tokenizer import build_tokenizer, hue_token_ids, load_tokenizer
from swmctl.model.train import TrainConfig, train

TINY = {"d_model": 32, "conv_channels": 32, "head_hidden": 64, "question_layers": 1, "dynamics_layers": 1,
        "image_size": (45, 80), "colour_prior": True}
TRAIN_QUESTIONS = ["Is the red moon touching the blue cube?", "Did the green star move?",
                   "Is the robotic peg touching the yellow pentagon?"]


def _hue_deg(rgb) -> float:
    a, b = cp.chroma_plane(np.asarray(rgb, np.float64))
    return math.degrees(math.atan2(b, a)) % 360


def test_colour_table_gives_the_hues_of_the_block_colours():
    table = cp.colour_table()
    for name, bin_ in {"red": 0, "yellow": 4, "green": 8, "blue": 16, "purple": 20, "violet": 20,
                       "magenta": 20, "fuchsia": 20}.items():
        assert cp.hue_bin(table[name]) == bin_, name
    for grey in ("white", "black", "silver", "grey", "linen"):
        assert grey not in table  # achromatic names name no hue
    # the rendered LangTable colours fall in the same bins as their CSS4 names
    for name, rgb in COLORS.items():
        assert cp.hue_bin(_hue_deg(rgb)) == cp.hue_bin(table[name]), name


def test_tokenizer_maps_colour_words_it_never_saw(tmp_path):
    tok = build_tokenizer(TRAIN_QUESTIONS, colour_bins=cp.BINS)
    ids = hue_token_ids(tok, cp.BINS)
    assert ids == list(range(len(tok) - cp.BINS, len(tok)))  # the last ids, in bin order
    for q in ("Is the purple cube left of the violet star?", "Is the MAGENTA cube near the Fuchsia star?"):
        toks = tok.tokenize(q)
        assert toks.count("hue20") == 2, toks  # both colour words, whatever the other words
    assert tok.tokenize("Is the red moon touching the blue cube?")[2] == "hue00"
    assert cp.replace_colour_words("The Violet star") == "the hue20 star"
    tok.save_pretrained(tmp_path)
    assert load_tokenizer(tmp_path).tokenize("the violet star") == ["the", "hue20", "star"]
    plain = build_tokenizer(TRAIN_QUESTIONS)  # without the prior "violet" has no meaning
    assert plain.tokenize("the violet star")[1] == plain.unk_token
    with pytest.raises(SwmctlError, match="without the colour prior"):
        hue_token_ids(plain, cp.BINS)


def test_rotation_turns_pixel_hues_and_hue_tokens_together():
    tok = build_tokenizer(TRAIN_QUESTIONS, colour_bins=cp.BINS)
    hue_ids = torch.tensor(hue_token_ids(tok, cp.BINS))
    red = torch.tensor(COLORS["red"]).view(1, 3, 1, 1).expand(2, 3, 4, 4).clone()
    enc = tok(["Is the red moon touching the blue cube?", "Is the red moon touching the blue cube?"],
              return_tensors="pt", padding=True)
    ids = enc["input_ids"]

    class Always:  # rotate image 0 by 90 degrees, image 1 not at all
        def random(self, n):
            return np.array([0.0, 1.0])[:n]

        def choice(self, options, size):
            return np.array([90] * size)

    images, turned = cp.rotate_hues(red, ids, torch.tensor([0, 1]), hue_ids, 0.5, Always())
    assert _hue_deg(images[0, :, 0, 0].numpy()) == pytest.approx(90, abs=0.5)
    assert torch.equal(images[1], red[1])
    assert tok.convert_ids_to_tokens(turned[0])[2:8] == ["hue06", "moon", "touching", "the", "hue22", "cube"]
    assert torch.equal(turned[1], ids[1])
    same, same_ids = cp.rotate_hues(red, ids, torch.tensor([0, 1]), hue_ids, 0.0, np.random.default_rng(0))
    assert torch.equal(same, red) and torch.equal(same_ids, ids)


def test_augmented_training_blocks_never_take_a_named_colour():
    """The rotations never show a training block in the hue of red/yellow/green/blue/purple, so the
    out-of-distribution block set (purple; new colour/shape pairs) stays unseen."""
    named = [_hue_deg(rgb) for rgb in COLORS.values()]
    train_hues = {_hue_deg(COLORS[color_of(b)]) for b in BLOCK_SETS["train"]}
    for rot in cp.ROTATIONS_DEG:
        for h in train_hues:
            for n in named:
                gap = abs((h + rot - n + 180) % 360 - 180)
                assert gap >= 15, (rot, h, n)


def _tiny_model() -> SemanticWorldModel:
    torch.manual_seed(0)
    stats = ActionStats.from_bounds(-0.03, 0.03, dim=2)
    return SemanticWorldModel.build(TRAIN_QUESTIONS, stats, "langtable", (180, 320), **TINY)


def test_an_unseen_colour_word_finds_its_pixels():
    model = _tiny_model()
    net = model.network
    with torch.no_grad():  # no learned preference: only the prior says where to look
        net.role_query.weight.zero_()
        net.role_query.bias.zero_()
        net.colour_log_scale.fill_(math.log(300.0))
    img = np.full((180, 320, 3), 51, np.uint8)  # the grey board
    img[20:60, 20:60] = (np.array(COLORS["purple"]) * 255).astype(np.uint8)
    img[100:140, 200:240] = (np.array(COLORS["red"]) * 255).astype(np.uint8)
    ids, am = model.tokenize(["Is the violet cube touching the robot?"])  # "violet": never in training
    with torch.no_grad():
        feats = net.encode_image(model.preprocess(img))
        out = net(feats, torch.zeros(1, dtype=torch.long), ids, am, torch.zeros(1, 0, 2),
                  torch.zeros(1, 0, dtype=torch.bool), return_attention=True)
    att = out["attention"][0, 0]  # role 0 over the 23x40 map
    h, w = att.shape
    ys, xs = torch.meshgrid(torch.arange(h) * 180 / h, torch.arange(w) * 320 / w, indexing="ij")
    on_purple = ((ys >= 12) & (ys < 64) & (xs >= 12) & (xs < 64)).float()
    on_red = ((ys >= 92) & (ys < 144) & (xs >= 192) & (xs < 244)).float()
    assert float((att * on_purple).sum()) > 0.9
    assert float((att * on_red).sum()) < 0.02


def test_save_load_keeps_the_prior(tmp_path):
    model = _tiny_model()
    model.network.eval()
    img = np.random.default_rng(0).integers(0, 255, (180, 320, 3)).astype(np.uint8)
    q = ["Is the purple cube touching the red moon?"]
    before = model.prob_yes(img, np.zeros((4, 2), np.float32), q)
    model.save(tmp_path / "m")
    after = SemanticWorldModel.load(tmp_path / "m").prob_yes(img, np.zeros((4, 2), np.float32), q)
    assert np.isfinite(after).all() and np.allclose(before, after, atol=1e-6)


@pytest.fixture(scope="module")
def saqa_with_ood(tmp_path_factory):
    root = tmp_path_factory.mktemp("cp")
    collect(CollectConfig(env="langtable", policy="play", max_steps=10), [0, 1, 2], root / "play")
    collect(CollectConfig(env="langtable", policy="play", max_steps=10, ood=True), [0, 5], root / "play_ood")
    make_saqa([root / "play", root / "play_ood"], root / "saqa", SaqaOptions(horizons=2, max_horizon=6, seed=0),
              make_rule("2,5"))
    return root / "saqa"


def test_training_with_the_prior_never_reads_ood_rows(saqa_with_ood, tmp_path, monkeypatch):
    read: set[int] = set()
    get = EpisodeCache.get

    def spy(self, collection, seed):
        read.add(int(collection))
        return get(self, collection, seed)

    monkeypatch.setattr(EpisodeCache, "get", spy)
    cfg = TrainConfig(max_steps=6, eval_every=6, eval_rows=64, images_per_batch=4, questions_per_image=8,
                      warmup_steps=1, hue_augment=1.0, rank_eval_groups=10,
                      model={k: v for k, v in TINY.items() if k != "image_size"})
    logs: list[dict] = []
    train(saqa_with_ood, tmp_path / "run", cfg, on_log=logs.append)
    assert len(logs) == 6 and all(np.isfinite(r["loss"]) for r in logs)
    assert read == {0}  # collection 1 (the OOD block set) was never loaded
    assert SemanticWorldModel.load(tmp_path / "run" / "last").config.colour_prior


def test_hue_augment_options_are_checked(saqa_with_ood, tmp_path):
    with pytest.raises(SwmctlError, match="probability"):
        TrainConfig(hue_augment=1.5).check()
    cfg = TrainConfig(max_steps=2, hue_augment=0.5, images_per_batch=2, questions_per_image=4,
                      model={k: v for k, v in TINY.items() if k not in ("image_size", "colour_prior")})
    with pytest.raises(SwmctlError, match="colour prior"):
        train(saqa_with_ood, tmp_path / "run", cfg)


def test_questions_are_grouped_by_what_is_new():
    from swmctl.model.metrics import novelty_report, question_novelty

    assert question_novelty("Is the purple cube touching the red moon?") == "unseen colour"
    assert question_novelty("Is the blue star left of the red moon?") == "new pairing"
    assert question_novelty("Did the green star move?") == "training blocks"
    assert question_novelty("Did the robotic peg move up?") == "no block"
    acc, rows = novelty_report(np.array([True, False, True]),
                               ["Did the purple cube move?", "Did the purple star move?", "Did the peg move up?"])
    assert acc == {"no block": 1.0, "unseen colour": 0.5} and rows == {"no block": 1, "unseen colour": 2}
