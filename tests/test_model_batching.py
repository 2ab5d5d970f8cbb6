"""World-model batches from a real (tiny) LangTable SAQA dataset."""

import numpy as np
import pytest
import torch

from swmctl.data.collect import collect
from swmctl.data.saqa import SaqaDataset
from swmctl.data.saqa.generate import SaqaOptions, make_saqa
from swmctl.data.saqa.splits import make_rule
from swmctl.envs import CollectConfig, get_world
from swmctl.errors import SwmctlError
from swmctl.model.actions import ActionStats
from swmctl.model.batching import GroupedBatcher, downsample
from swmctl.model.mentions import ROBOT, object_mentions
from swmctl.model.tokenizer import build_tokenizer


@pytest.fixture(scope="module")
def saqa(tmp_path_factory):
    root = tmp_path_factory.mktemp("lt")
    collect(CollectConfig(env="langtable", policy="play", max_steps=12), [0, 1, 2], root / "play")
    make_saqa([root / "play"], root / "saqa", SaqaOptions(horizons=3, max_horizon=6, seed=0), make_rule("2"))
    return root / "saqa"


def test_downsample_averages_blocks():
    frames = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(1, 4, 6, 3)
    out = downsample(frames, (2, 3))
    assert out.shape == (1, 2, 3, 3)
    assert out[0, 0, 0, 0] == int(frames[0, :2, :2, 0].mean() + 0.5)
    with pytest.raises(SwmctlError):
        downsample(frames, (3, 3))


def test_batches_group_questions_by_start_frame(saqa):
    ds = SaqaDataset(saqa, "train")
    tok = build_tokenizer(ds.table["question"].to_pylist())
    stats = ActionStats.from_bounds(-0.03, 0.03, dim=2)
    b = GroupedBatcher(ds, tok, stats, (90, 160), max_actions=8, images=3, questions_per_image=5, seed=0).next()
    assert b.pixel_values.shape == (3, 3, 90, 160) and 0 <= b.pixel_values.min() and b.pixel_values.max() <= 1
    assert b.image_index.tolist() == [0] * 5 + [1] * 5 + [2] * 5
    assert b.labels.shape == (15,) and b.input_ids.shape[0] == 15
    assert torch.equal(b.action_mask.sum(1), b.horizons)  # one action per step of the horizon
    assert torch.all(b.actions.abs() <= 1) and torch.all(b.actions[~b.action_mask] == 0)
    assert torch.all(b.target_mask[:, -1])  # the robot's position is always a target


def test_targets_are_the_named_objects_image_positions(saqa):
    ds = SaqaDataset(saqa, "train")
    tok = build_tokenizer(ds.table["question"].to_pylist())
    batcher = GroupedBatcher(ds, tok, ActionStats.from_bounds(-0.03, 0.03, dim=2), (90, 160), max_actions=8,
                             images=1, questions_per_image=1, seed=3)
    world = get_world("langtable")
    for r in np.random.default_rng(0).choice(len(ds), 20, replace=False):
        b = batcher.make_batch([np.array([r])])
        row = ds[int(r)]
        ep = ds.store(0).load(row.seed)
        pos = world.image_positions(ep.states, ep.attrs)
        names = world.object_names(ep.attrs)
        for k, o in enumerate(object_mentions(row.question, names)[:2]):
            j = -1 if o == ROBOT else o
            assert np.allclose(b.target_now[0, k], pos[row.start, j])
            assert np.allclose(b.target_future[0, k], pos[row.start + row.horizon, j])
            # the per-step path: after action s the state start + s, ending at the future target
            assert b.target_path.shape == (1, row.horizon, 3, 2)
            for s in range(row.horizon):
                assert np.allclose(b.target_path[0, s, k], pos[row.start + s + 1, j])
            if row.horizon:
                assert torch.equal(b.target_path[0, -1, k], b.target_future[0, k])


def test_no_leakage_between_train_and_test_batches(saqa):
    train, test = SaqaDataset(saqa, "train"), SaqaDataset(saqa, "test")
    assert set(np.unique(train.seeds)) == {0, 1} and set(np.unique(test.seeds)) == {2}
