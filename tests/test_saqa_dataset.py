"""The reader the world-model trainer uses: rows, examples (frames + action slices), weights."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from swmctl.data.saqa.dataset import SaqaDataset
from swmctl.data.saqa.generate import SaqaOptions, make_saqa
from swmctl.data.saqa.splits import make_rule
from swmctl.data.saqa.synthetic import write_collection
from swmctl.data.store import TrajectoryStore
from swmctl.errors import SwmctlError


@pytest.fixture(scope="module")
def ds_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("saqa_ds")
    lt = write_collection(root / "lt", "langtable", list(range(6)), steps=30)
    og = write_collection(root / "og", "ogbench", list(range(3)), steps=25)
    out = root / "ds"
    make_saqa([lt, og], out, SaqaOptions(max_horizon=10), make_rule(test_seeds="5"))
    return out, lt, og


def test_rows_and_examples(ds_dir):
    out, lt, og = ds_dir
    ds = SaqaDataset(out, split="train")
    assert len(ds) > 1000
    stores = {str(lt.resolve()): TrajectoryStore(lt), str(og.resolve()): TrajectoryStore(og)}
    rng = np.random.default_rng(0)
    seen_h0 = False
    for i in rng.choice(len(ds), 200, replace=False):
        row = ds[i]
        assert row.split == "train" and row.seed != 5
        image, actions, q, a = ds.get_example(i)
        assert q == row.question and a == row.answer
        assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[-1] == 3
        assert int(image[0, 0, 0]) == row.start % 256  # synthetic frames encode their index
        ep_actions = stores[row.collection].group(row.seed)["actions"][()]
        assert actions.dtype == np.float32 and actions.shape == (row.horizon, ep_actions.shape[1])
        np.testing.assert_array_equal(actions, ep_actions[row.start:row.start + row.horizon])
        assert int(ds.end_image(i)[0, 0, 0]) == (row.start + row.horizon) % 256
        seen_h0 |= row.horizon == 0
    assert seen_h0
    assert ds[-1] == ds[len(ds) - 1]
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_sampling_weights_balance_family_and_answer(ds_dir):
    ds = SaqaDataset(ds_dir[0], split="train")
    w = ds.sampling_weights()
    assert w.shape == (len(ds),) and abs(w.mean() - 1.0) < 1e-9
    fam, ans = ds.families(), ds.answers
    mass = {}
    for f, a, x in zip(fam, ans, w):
        mass[(f, bool(a))] = mass.get((f, bool(a)), 0.0) + x
    vals = np.array(list(mass.values()))
    np.testing.assert_allclose(vals, vals[0], rtol=1e-9)  # every (family, answer) cell weighs the same
    raw = {k: ((fam == k[0]) & (ans == k[1])).sum() for k in mass}
    assert max(raw.values()) > 3 * min(raw.values())  # ... although the raw counts are very unequal


def test_pickles_without_handles(ds_dir):
    ds = SaqaDataset(ds_dir[0], split="test")
    ds.get_example(0)  # opens an HDF5 handle
    ds2 = pickle.loads(pickle.dumps(ds))
    assert ds2._stores == {}
    assert ds2[3] == ds[3]
    np.testing.assert_array_equal(ds2.get_example(3)[1], ds.get_example(3)[1])


def test_reader_errors(ds_dir, tmp_path):
    out = ds_dir[0]
    with pytest.raises(SwmctlError, match="no such SAQA dataset"):
        SaqaDataset(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SwmctlError, match="not a SAQA dataset"):
        SaqaDataset(tmp_path / "empty")
    with pytest.raises(SwmctlError, match="unknown split"):
        SaqaDataset(out, split="validation")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "meta.json").write_text((out / "meta.json").read_text())
    (bad / "saqa.parquet").write_bytes((out / "saqa.parquet").read_bytes()[:5000])  # truncated
    with pytest.raises(SwmctlError, match="cannot read"):
        SaqaDataset(bad)
    (bad / "saqa.parquet").write_bytes((out / "saqa.parquet").read_bytes())
    meta = json.loads((out / "meta.json").read_text())
    meta["rows"] += 1
    (bad / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(SwmctlError, match="incomplete"):
        SaqaDataset(bad)
    (bad / "meta.json").write_text("{not json")
    with pytest.raises(SwmctlError, match="corrupt"):
        SaqaDataset(bad)
