"""Held-out splits by episode seed: no test seed ever in train, OOD collections kept apart."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from swmctl.data.saqa.dataset import SaqaDataset
from swmctl.data.saqa.generate import SaqaOptions, make_saqa
from swmctl.data.saqa.splits import make_rule, seed_hash01
from swmctl.data.saqa.synthetic import write_collection
from swmctl.errors import SwmctlError


@pytest.fixture(scope="module")
def colls(tmp_path_factory):
    root = tmp_path_factory.mktemp("split_colls")
    expert = write_collection(root / "expert", "langtable", list(range(0, 20)), steps=8)
    rand = write_collection(root / "random", "langtable", list(range(10, 30)), steps=8)
    ood = write_collection(root / "ood", "langtable", list(range(0, 6)) + [40, 41], steps=8, ood=True)
    return expert, rand, ood


def _rows(out):
    t = pq.read_table(out / "saqa.parquet", columns=["seed", "split", "ood", "collection"]).to_pydict()
    return {k: np.array(v) for k, v in t.items()}


def test_listed_test_seeds_never_leak_into_train(colls, tmp_path):
    out = tmp_path / "ds"
    make_saqa(list(colls), out, SaqaOptions(max_horizon=5), make_rule(test_seeds="15-19,40"))
    r = _rows(out)
    test_seeds = set(range(15, 20)) | {40}
    train = set(r["seed"][r["split"] == "train"].tolist())
    assert train and not (train & test_seeds)
    assert set(r["seed"][r["split"] == "test"].tolist()) == set(range(15, 20))
    # OOD collection: held-out seeds go to ood_test, the others to ood_train, never to train/test
    assert set(r["split"][r["ood"]].tolist()) == {"ood_train", "ood_test"}
    assert set(r["seed"][r["split"] == "ood_test"].tolist()) == {40}
    assert not r["ood"][np.isin(r["split"], ["train", "test"])].any()
    # the reader agrees
    tr, te = SaqaDataset(out, "train"), SaqaDataset(out, "test")
    assert not set(tr.seeds.tolist()) & set(te.seeds.tolist())
    assert set(SaqaDataset(out, "ood").seeds.tolist()) == {40}
    assert len(tr) + len(te) + len(SaqaDataset(out, "ood_train")) + len(SaqaDataset(out, "ood")) == len(
        SaqaDataset(out, "all"))


def test_fraction_rule_is_per_seed_and_fixed(colls, tmp_path):
    make_saqa(list(colls[:2]), tmp_path / "a", SaqaOptions(max_horizon=5, seed=0), make_rule(test_fraction=0.3))
    make_saqa(list(colls[:2]), tmp_path / "b", SaqaOptions(max_horizon=5, seed=7), make_rule(test_fraction=0.3))
    ra, rb = _rows(tmp_path / "a"), _rows(tmp_path / "b")
    for r in (ra, rb):
        tr = set(r["seed"][r["split"] == "train"].tolist())
        te = set(r["seed"][r["split"] == "test"].tolist())
        assert tr and te and not tr & te  # seeds 10-19 are in both collections: same split in both
    # the split depends on the seed only, not on the generation seed
    assert set(ra["seed"][ra["split"] == "test"].tolist()) == set(rb["seed"][rb["split"] == "test"].tolist())
    expected = {s for s in range(30) if seed_hash01(np.array([s]))[0] < 0.3}
    assert set(ra["seed"][ra["split"] == "test"].tolist()) == expected


def test_hash_fraction_is_close_to_requested():
    f = (seed_hash01(np.arange(20000)) < 0.2).mean()
    assert 0.19 < f < 0.21


def test_bad_split_options():
    with pytest.raises(SwmctlError, match="not both"):
        make_rule(test_seeds="1-3", test_fraction=0.1)
    with pytest.raises(SwmctlError, match=r"\[0, 1\)"):
        make_rule(test_fraction=1.5)
    with pytest.raises(SwmctlError, match="bad seed range"):
        make_rule(test_seeds="a-b")
