"""Training loop: a tiny run lowers the loss, writes best/last checkpoints, resumes, validates config."""

import json

import pytest

from swmctl.data.collect import collect
from swmctl.data.saqa.generate import SaqaOptions, make_saqa
from swmctl.data.saqa.splits import make_rule
from swmctl.envs import CollectConfig
from swmctl.errors import SwmctlError
from swmctl.model.swm import SemanticWorldModel
from swmctl.model.train import TrainConfig, eval_only, train

TINY = {"d_model": 32, "conv_channels": 32, "head_hidden": 64, "question_layers": 1, "dynamics_layers": 1}


@pytest.fixture(scope="module")
def saqa(tmp_path_factory):
    root = tmp_path_factory.mktemp("lt")
    collect(CollectConfig(env="langtable", policy="play", max_steps=12), [0, 1, 2, 3], root / "play")
    make_saqa([root / "play"], root / "saqa", SaqaOptions(horizons=3, max_horizon=8, seed=0), make_rule("3"))
    return root / "saqa"


def test_tiny_run_lowers_the_loss_and_resumes(saqa, tmp_path):
    cfg = TrainConfig(max_steps=40, eval_every=20, eval_rows=256, images_per_batch=4, questions_per_image=16,
                      lr=3e-3, warmup_steps=5, model=TINY)
    logs = []
    train(saqa, tmp_path / "run", cfg, on_log=logs.append)
    assert len(logs) == 40
    first, last = sum(r["loss"] for r in logs[:5]) / 5, sum(r["loss"] for r in logs[-5:]) / 5
    assert last < first, (first, last)
    for ck in ("best", "last"):
        assert (tmp_path / "run" / ck / "model.safetensors").is_file()
    lines = [json.loads(x) for x in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in lines] == [20, 40] and "balanced_accuracy" in lines[-1]["test"]
    # resume: a longer budget continues from step 40, not from scratch
    more = []
    train(saqa, tmp_path / "run", TrainConfig(**{**cfg.__dict__, "max_steps": 50}), on_log=more.append)
    assert more[0]["step"] == 41 and more[-1]["step"] == 50
    reports = eval_only(tmp_path / "run" / "last", saqa, max_rows=200)
    assert 0.0 <= reports["test"].accuracy <= 1.0 and reports["test"].n == 200
    assert SemanticWorldModel.load(tmp_path / "run" / "best").world == "langtable"


def test_config_errors(tmp_path):
    p = tmp_path / "cfg.yaml"
    p.write_text("lr: [1, 2\n")
    with pytest.raises(SwmctlError, match="malformed YAML"):
        TrainConfig.from_yaml(p)
    p.write_text("learning_rate: 0.1\n")
    with pytest.raises(SwmctlError, match="unknown config option"):
        TrainConfig.from_yaml(p)
    p.write_text("max_steps: 0\n")
    with pytest.raises(SwmctlError, match="max_steps"):
        TrainConfig.from_yaml(p)
    with pytest.raises(SwmctlError, match="cannot read"):
        TrainConfig.from_yaml(tmp_path / "missing.yaml")
    assert TrainConfig.from_yaml(None, {"lr": 5e-4}).lr == 5e-4


def test_learning_rate_warms_up_then_anneals_over_the_tighter_budget():
    from swmctl.model.train import lr_factor

    cfg = TrainConfig(max_steps=1000, max_minutes=10, warmup_steps=10)
    assert lr_factor(cfg, 0, 0) == pytest.approx(0.1) and lr_factor(cfg, 9, 0) == pytest.approx(1.0)
    assert lr_factor(cfg, 10, 0) == pytest.approx(1.0, abs=1e-3)
    assert lr_factor(cfg, 500, 0) == pytest.approx(0.55)  # halfway through the steps
    assert lr_factor(cfg, 20, 300) == pytest.approx(0.55)  # halfway through the time
    assert lr_factor(cfg, 20, 10_000) == pytest.approx(0.1)


def test_continuing_on_another_dataset_restarts_the_best_checkpoint(saqa, tmp_path):
    import shutil

    import torch

    cfg = TrainConfig(max_steps=10, eval_every=10, eval_rows=128, images_per_batch=4, questions_per_image=8,
                      model=TINY)
    train(saqa, tmp_path / "run", cfg)
    state_path = tmp_path / "run" / "trainer_state.pt"
    state = torch.load(state_path, weights_only=True)
    state["best"] = 1.0  # an unbeatable score on the first dataset's test split
    torch.save(state, state_path)
    other = tmp_path / "saqa_v2"
    shutil.copytree(saqa, other)
    train(other, tmp_path / "run", TrainConfig(**{**cfg.__dict__, "max_steps": 20}))
    # the old score belongs to another test split: best/ is the new dataset's best, not frozen
    assert f"data: {other}" in (tmp_path / "run" / "best" / "README.md").read_text()
    assert torch.load(state_path, weights_only=True)["best"] < 1.0


def test_path_head_learns_the_per_step_positions_and_needs_its_flag(saqa, tmp_path):
    import torch

    from swmctl.data.saqa import SaqaDataset
    from swmctl.model.batching import GroupedBatcher

    cfg = TrainConfig(max_steps=30, eval_every=30, eval_rows=128, images_per_batch=4, questions_per_image=16,
                      lr=3e-3, warmup_steps=5, aux_weight=1.0, path_weight=5.0, model={**TINY, "path_head": True})
    logs = []
    train(saqa, tmp_path / "run", cfg, on_log=logs.append)
    assert logs[-1]["path"] < logs[0]["path"], (logs[0]["path"], logs[-1]["path"])
    m = SemanticWorldModel.load(tmp_path / "run" / "last")
    assert m.network.config.path_head
    ds = SaqaDataset(saqa, "test")
    b = GroupedBatcher(ds, m.tokenizer, m.action_stats, tuple(m.network.config.image_size), max_actions=8,
                       images=2, questions_per_image=8, seed=0).next()
    with torch.no_grad():
        out = m.network(m.network.encode_image(b.pixel_values), b.image_index, b.input_ids, b.attention_mask,
                        b.actions, b.action_mask)
    assert out["object_path"].shape == b.target_path.shape
    with pytest.raises(SwmctlError, match="path_head"):
        train(saqa, tmp_path / "run2", TrainConfig(**{**cfg.__dict__, "model": TINY}))


def test_init_from_fine_tunes_a_trained_model_from_its_weights(saqa, tmp_path):
    import torch

    from swmctl.model.actions import ActionStats

    cfg = TrainConfig(max_steps=6, eval_every=6, eval_rows=64, images_per_batch=2, questions_per_image=8, model=TINY)
    train(saqa, tmp_path / "a", cfg)
    start = SemanticWorldModel.load(tmp_path / "a" / "best")
    fine = TrainConfig(**{**cfg.__dict__, "model": {}, "max_steps": 1, "lr": 1e-12, "warmup_steps": 1,
                          "init_from": str(tmp_path / "a")})
    train(saqa, tmp_path / "b", fine)
    tuned = SemanticWorldModel.load(tmp_path / "b" / "last")
    # one step at a vanishing learning rate: the weights are the start's, not a fresh initialisation
    a, b = start.network.state_dict(), tuned.network.state_dict()
    assert a.keys() == b.keys() and all(torch.allclose(a[k].float(), b[k].float(), atol=1e-6) for k in a)
    assert tuned.tokenizer.get_vocab() == start.tokenizer.get_vocab()
    assert f"fine-tuned from: {tmp_path / 'a'}" in (tmp_path / "b" / "last" / "README.md").read_text()
    # a model of another world, or one whose vocabulary misses the data's words, is a one-line error
    other = SemanticWorldModel.build(["Is the blue cube on top of the red cube?"],
                                     ActionStats.from_bounds(-1, 1, dim=5), "ogbench", (224, 224),
                                     image_size=(56, 56), max_actions=8, **TINY)
    other.save(tmp_path / "og")
    with pytest.raises(SwmctlError, match="is a ogbench model"):
        train(saqa, tmp_path / "c", TrainConfig(**{**fine.__dict__, "init_from": str(tmp_path / "og")}))
    narrow = SemanticWorldModel.build(["Is the red moon touching the blue cube?"], start.action_stats, "langtable",
                                      start.source_image_size, image_size=(56, 56), max_actions=8, **TINY)
    narrow.save(tmp_path / "narrow")  # its vocabulary: one question and the world's object words
    with pytest.raises(SwmctlError, match="vocabulary lacks a word"):
        train(saqa, tmp_path / "e", TrainConfig(**{**fine.__dict__, "init_from": str(tmp_path / "narrow")}))
    with pytest.raises(SwmctlError, match="drop the model: options"):
        TrainConfig(**{**fine.__dict__, "model": TINY}).check()
    with pytest.raises(SwmctlError, match="no such model folder"):
        train(saqa, tmp_path / "d", TrainConfig(**{**fine.__dict__, "init_from": str(tmp_path / "missing")}))
