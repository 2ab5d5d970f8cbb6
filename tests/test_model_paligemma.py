"""The PaliGemma backbone on a tiny random local checkpoint: prefix-LM attention, save/load,
training through train(), LoRA, base-checkpoint validation and action gradients."""

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file
from tokenizers import Regex, Tokenizer, models, normalizers, pre_tokenizers
from transformers import GemmaConfig, PaliGemmaConfig, PaliGemmaForConditionalGeneration, PreTrainedTokenizerFast
from transformers import SiglipVisionConfig

from swmctl.data.collect import collect
from swmctl.data.saqa.generate import SaqaOptions, make_saqa
from swmctl.data.saqa.splits import make_rule
from swmctl.envs import CollectConfig
from swmctl.errors import SwmctlError
from swmctl.model.actions import ActionStats
from swmctl.model.paligemma import PaliGemmaSWM, PromptTokenizer, check_base_model
from swmctl.model.swm import SemanticWorldModel
from swmctl.model.tokenizer import ANSWERS, WORLD_WORDS, words_of
from swmctl.model.train import TrainConfig, _all_questions, train

QS = ["Is the red moon touching the blue cube?", "Is the robotic peg left of the red moon?"]
STATS = ActionStats.from_bounds(-0.03, 0.03, dim=2)
SPECIALS = ["<pad>", "<eos>", "<bos>", "<unk>", "<image>", "\n"]  # Gemma's order: pad 0, eos 1, bos 2


def tiny_tokenizer(texts):
    words = sorted(set(WORLD_WORDS) | set(ANSWERS) | {w for t in texts for w in words_of(t)})
    vocab = {w: i for i, w in enumerate(SPECIALS + [w for w in words if w not in SPECIALS])}
    core = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    core.normalizer = normalizers.Lowercase()
    # words, punctuation and "\n" are tokens; other whitespace separates them
    core.pre_tokenizer = pre_tokenizers.Split(Regex(r"\w+|[^\w\s]|\n"), behavior="removed", invert=True)
    return PreTrainedTokenizerFast(tokenizer_object=core, pad_token="<pad>", unk_token="<unk>", bos_token="<bos>",
                                   eos_token="<eos>", additional_special_tokens=["<image>"])


def make_base(path, texts, seed=0):
    """A tiny random PaliGemma (SigLIP 28 px / patch 14 = 4 image tokens, a 2-layer Gemma) on disk."""
    tok = tiny_tokenizer(texts)
    vision = SiglipVisionConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                                image_size=28, patch_size=14, vision_use_head=False)
    text = GemmaConfig(vocab_size=len(tok), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                       num_attention_heads=2, num_key_value_heads=1, head_dim=16, initializer_range=0.1)
    cfg = PaliGemmaConfig(vision_config=vision, text_config=text, image_token_index=tok.convert_tokens_to_ids("<image>"),
                          projection_dim=32, hidden_size=32, vocab_size=len(tok))
    torch.manual_seed(seed)
    PaliGemmaForConditionalGeneration(cfg).save_pretrained(path)
    tok.save_pretrained(path)
    return path


@pytest.fixture(scope="module")
def saqa(tmp_path_factory):
    root = tmp_path_factory.mktemp("pg_lt")
    collect(CollectConfig(env="langtable", policy="play", max_steps=12), [0, 1, 2], root / "play")
    make_saqa([root / "play"], root / "saqa", SaqaOptions(horizons=3, max_horizon=8, seed=0), make_rule("2"))
    return root / "saqa"


@pytest.fixture(scope="module")
def base(saqa, tmp_path_factory):
    return make_base(tmp_path_factory.mktemp("pg_base") / "tiny-paligemma", _all_questions(saqa) + QS)


@pytest.fixture(scope="module")
def model(base):
    torch.manual_seed(0)
    m = SemanticWorldModel.build([], STATS, "langtable", (180, 320), base_model=base, max_actions=8)
    m.network.eval()
    return m


@pytest.fixture(scope="module")
def image():
    return np.random.default_rng(0).integers(0, 255, (180, 320, 3), dtype=np.uint8)


def test_prompt_format_and_config_come_from_the_checkpoint(model):
    tok = model.tokenizer
    enc = tok(QS, truncation=True, max_length=6)
    bos, nl = tok.bos_token_id, tok.convert_tokens_to_ids("\n")
    assert enc["input_ids"].shape == (2, 6) and (enc["input_ids"][:, 0] == bos).all()
    assert (enc["input_ids"][:, -1] == nl).all()  # truncation keeps <bos> ... "\n"
    full = tok(QS[:1])["input_ids"][0].tolist()
    assert tok.convert_ids_to_tokens(full) == ["<bos>", *words_of(QS[0]), "\n"]
    assert model.config.image_size == [28, 28] and model.config.max_actions == 8
    no, yes = model.config.answer_token_ids
    assert tok.convert_ids_to_tokens([no, yes]) == ["no", "yes"]


def _inputs(model, question, actions):
    feats = model.network.encode_image(model.preprocess(np.full((180, 320, 3), 100, np.uint8)))
    enc = model.tokenizer([question])
    acts = torch.as_tensor(actions, dtype=torch.float32)[None]
    return feats, torch.zeros(1, dtype=torch.long), enc["input_ids"], enc["attention_mask"], acts, \
        torch.ones(acts.shape[:2], dtype=torch.bool)


@torch.no_grad()
def test_prefix_lm_attention(model):
    net, tok = model.network, model.tokenizer
    acts = torch.tensor([[0.5, -0.2], [0.1, 0.9], [-0.7, 0.3]])
    feats, idx, ids, am, a, amask = _inputs(model, QS[0], acts)
    yes, no, eos = tok.convert_tokens_to_ids(["yes", "no", "<eos>"])
    plain = net(feats, idx, ids, am, a, amask)
    with_yes = net(feats, idx, ids, am, a, amask, answer_ids=torch.tensor([[yes, eos]]))
    with_no = net(feats, idx, ids, am, a, amask, answer_ids=torch.tensor([[no, yes]]))
    n_prefix = feats.shape[1] + a.shape[1] + ids.shape[1]
    # the answer cannot change the prefix, nor the logits read before it
    assert torch.allclose(with_yes["hidden_states"][:, :n_prefix], with_no["hidden_states"][:, :n_prefix], atol=1e-6)
    assert torch.allclose(with_yes["hidden_states"][:, :n_prefix], plain["hidden_states"], atol=1e-6)
    assert torch.allclose(with_yes["logits"], with_no["logits"], atol=1e-6)
    assert torch.allclose(with_yes["logits"], plain["logits"], atol=1e-6)
    # causal over the answer: its first token does not see the second
    with_yes_yes = net(feats, idx, ids, am, a, amask, answer_ids=torch.tensor([[yes, yes]]))
    assert torch.allclose(with_yes["hidden_states"][:, n_prefix], with_yes_yes["hidden_states"][:, n_prefix], atol=1e-6)
    # bidirectional prefix: a later question word and a later action change the first image token
    other = model.tokenizer([QS[0].replace("blue cube", "green star")])
    changed = net(feats, idx, other["input_ids"], other["attention_mask"], a, amask)
    assert not torch.allclose(changed["hidden_states"][:, 0], plain["hidden_states"][:, 0], atol=1e-4)
    a2 = a.clone()
    a2[0, -1] = torch.tensor([-0.9, -0.9])
    moved = net(feats, idx, ids, am, a2, amask)
    assert not torch.allclose(moved["hidden_states"][:, 0], plain["hidden_states"][:, 0], atol=1e-4)
    # padded actions are dropped from attention and do not shift the question's positions
    pad_a = torch.cat([a, torch.full((1, 2, 2), 5.0)], 1)
    pad_m = torch.cat([amask, torch.zeros(1, 2, dtype=torch.bool)], 1)
    assert torch.allclose(net(feats, idx, ids, am, pad_a, pad_m)["logits"], plain["logits"], atol=1e-5)


def test_save_load_roundtrip_gives_identical_scores(model, image, tmp_path):
    acts = np.random.default_rng(1).uniform(-0.03, 0.03, (5, 2)).astype(np.float32)
    p = model.prob_yes(image, acts, QS)
    model.save(tmp_path / "ck", {"steps": 0})
    loaded = SemanticWorldModel.load(tmp_path / "ck")
    assert isinstance(loaded.network, PaliGemmaSWM) and loaded.backbone == "paligemma"
    assert np.array_equal(p, loaded.prob_yes(image, acts, QS))
    names = {f.name for f in (tmp_path / "ck").iterdir()}
    assert {"config.json", "model.safetensors", "tokenizer.json", "action_stats.json", "swm.json", "README.md"} <= names
    assert not [n for n in names if n.endswith((".bin", ".pt", ".pkl"))]
    meta = json.loads((tmp_path / "ck" / "swm.json").read_text())
    assert meta["backbone"] == "paligemma" and meta["lora"] is False
    assert "PaliGemma" in (tmp_path / "ck" / "README.md").read_text()


def test_scores_batch_like_single_calls_and_gradients_reach_the_actions(model, image):
    cand = torch.from_numpy(np.random.default_rng(2).uniform(-0.03, 0.03, (3, 6, 2)).astype(np.float32))
    with torch.no_grad():
        batched = model.score(image, cand, QS, prefix_lengths=[0, 3, 6])
    for n in range(3):
        for j, plen in enumerate([0, 3, 6]):
            assert np.allclose(batched[n, j].numpy(), model.prob_yes(image, cand[n, :plen].numpy(), QS), atol=1e-5)
    g = cand.clone().requires_grad_(True)
    model.score(image, g, QS[:1], prefix_lengths=[4]).sum().backward()
    assert g.grad[:, :4].abs().sum() > 0
    assert torch.all(g.grad[:, 4:] == 0)  # actions after the only prefix cannot matter
    # several frames at zero horizon in one call (the AVD planner's predicted frames)
    frames = np.stack([image, image[::-1], 255 - image])
    with torch.no_grad():
        z = model.frames_logodds(frames, QS)
    for k, f in enumerate(frames):
        assert np.allclose(torch.sigmoid(z[k]).numpy(), model.prob_yes(f, None, QS), atol=1e-5)


def test_lora_trains_adapters_and_the_action_projection_only(base, image, tmp_path):
    torch.manual_seed(0)
    m = SemanticWorldModel.build([], STATS, "langtable", (180, 320), base_model=base, lora=True, max_actions=8,
                                 lora_r=4)
    trainable = {n for n, p in m.network.named_parameters() if p.requires_grad}
    assert {"action_projector.weight", "action_projector.bias"} <= trainable
    others = trainable - {"action_projector.weight", "action_projector.bias"}
    assert others and all(".lora_A." in n or ".lora_B." in n for n in others)
    assert all(".language_model." in n for n in others)  # the vision tower stays frozen
    net = m.network
    frozen = net.model.language_model.layers[0].self_attn.q_proj.base_layer.weight
    before_p, before_frozen = net.action_projector.weight.detach().clone(), frozen.detach().clone()
    opt = torch.optim.AdamW([p for p in net.parameters() if p.requires_grad], lr=1e-2)
    cand = torch.full((2, 4, 2), 0.01)
    (-m.score(image, cand, QS).log().sum()).backward()
    opt.step()
    assert not torch.equal(net.action_projector.weight, before_p)
    assert torch.equal(frozen, before_frozen)
    # adapters (made non-zero so they matter) survive save / load
    with torch.no_grad():
        for n, p in net.named_parameters():
            if ".lora_B." in n:
                p.normal_(std=0.5)
    m.network.eval()
    p = m.prob_yes(image, cand[0].numpy(), QS)
    m.save(tmp_path / "ck")
    assert (tmp_path / "ck" / "adapter" / "adapter_model.safetensors").is_file()
    assert json.loads((tmp_path / "ck" / "swm.json").read_text())["lora"] is True
    loaded = SemanticWorldModel.load(tmp_path / "ck")
    assert loaded.network.lora and np.allclose(p, loaded.prob_yes(image, cand[0].numpy(), QS), atol=1e-6)


def test_tiny_training_run_lowers_the_loss_and_resumes(saqa, base, tmp_path):
    cfg = TrainConfig(max_steps=30, eval_every=30, eval_rows=64, images_per_batch=4, questions_per_image=8,
                      lr=3e-3, warmup_steps=3, model={"max_actions": 8})
    logs = []
    train(saqa, tmp_path / "run", cfg, on_log=logs.append, base_model=base)
    first, last = sum(r["loss"] for r in logs[:5]) / 5, sum(r["loss"] for r in logs[-5:]) / 5
    assert last < first, (first, last)
    assert logs[-1]["aux"] == 0.0 and "balanced_accuracy" in logs[-1]["test"]
    assert SemanticWorldModel.load(tmp_path / "run" / "last").backbone == "paligemma"
    more = []
    train(saqa, tmp_path / "run", TrainConfig(**{**cfg.__dict__, "max_steps": 32}), on_log=more.append, base_model=base)
    assert [r["step"] for r in more] == [31, 32]
    with pytest.raises(SwmctlError, match="embedded model"):
        train(saqa, tmp_path / "run", cfg)  # resuming asks for the run's own backbone
    lora_logs = []
    lcfg = TrainConfig(**{**cfg.__dict__, "max_steps": 2, "eval_every": 2})
    train(saqa, tmp_path / "lora", lcfg, on_log=lora_logs.append, base_model=base, lora=True)
    train(saqa, tmp_path / "lora", TrainConfig(**{**lcfg.__dict__, "max_steps": 3}), on_log=lora_logs.append,
          base_model=base, lora=True)  # the adapters' optimiser state fits the reloaded model
    assert [r["step"] for r in lora_logs] == [1, 2, 3]


def test_base_model_folder_is_validated(base, saqa, tmp_path):
    (tmp_path / "bert").mkdir()
    (tmp_path / "bert" / "config.json").write_text('{"model_type": "bert"}')
    (tmp_path / "noweights").mkdir()
    (tmp_path / "noweights" / "config.json").write_text((base / "config.json").read_text())
    (tmp_path / "noweights" / "pytorch_model.bin").write_bytes(b"")  # pickles are never loaded
    (tmp_path / "notok").mkdir()
    (tmp_path / "notok" / "config.json").write_text((base / "config.json").read_text())
    (tmp_path / "notok" / "model.safetensors").write_bytes((base / "model.safetensors").read_bytes())
    (tmp_path / "partial").mkdir()
    for f in base.iterdir():
        (tmp_path / "partial" / f.name).write_bytes(f.read_bytes())
    weights = load_file(base / "model.safetensors")
    del weights[sorted(weights)[0]]
    save_file(weights, tmp_path / "partial" / "model.safetensors", metadata={"format": "pt"})
    cases = [(lambda: check_base_model(tmp_path / "missing"), "no such base model folder"),
             (lambda: check_base_model(tmp_path), "config.json missing"),
             (lambda: check_base_model(tmp_path / "bert" / "config.json"), "is a file"),
             (lambda: SemanticWorldModel.build([], STATS, "langtable", (180, 320), base_model=tmp_path / "bert"),
              "not a PaliGemma checkpoint"),
             (lambda: check_base_model(tmp_path / "noweights"), "no safetensors weights"),
             (lambda: check_base_model(tmp_path / "notok"), "no tokenizer"),
             (lambda: SemanticWorldModel.build([], STATS, "langtable", (180, 320), base_model=tmp_path / "partial"),
              "is missing .* PaliGemma weight"),
             (lambda: SemanticWorldModel.build([], STATS, "langtable", (180, 320), base_model=base, d_model=64),
              "unknown PaliGemma model option"),
             (lambda: train(saqa, tmp_path / "run", TrainConfig(), lora=True), "--lora needs --base-model"),
             (lambda: train(saqa, tmp_path / "run", TrainConfig(), base_model=tmp_path / "bert"), "not a PaliGemma")]
    for call, msg in cases:
        with pytest.raises(SwmctlError, match=msg) as e:
            call()
        assert "\n" not in str(e.value)


def test_prompt_tokenizer_needs_bos():
    tok = tiny_tokenizer(QS)
    tok.bos_token = None
    with pytest.raises(SwmctlError, match="<bos>"):
        PromptTokenizer(tok)
