"""make-saqa generation: horizons, consistency with privileged state, determinism, balance, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from swmctl.data.saqa.generate import SaqaOptions, make_saqa
from swmctl.data.saqa.questions import FAMILIES, answer_question, get_family, question_text
from swmctl.data.saqa.splits import make_rule
from swmctl.data.saqa.synthetic import write_collection
from swmctl.data.store import MANIFEST, TrajectoryStore, new_manifest, save_manifest
from swmctl.errors import SwmctlError


@pytest.fixture(scope="module")
def colls(tmp_path_factory):
    root = tmp_path_factory.mktemp("saqa_colls")
    lt = write_collection(root / "lt", "langtable", list(range(8)), steps=40, episodes_per_shard=3)
    og = write_collection(root / "og", "ogbench", list(range(4)), steps=30)
    return lt, og


@pytest.fixture(scope="module")
def generated(colls, tmp_path_factory):
    out = tmp_path_factory.mktemp("saqa_out") / "ds"
    rep = make_saqa(list(colls), out, SaqaOptions(horizons=4, max_horizon=20, seed=0, chunk_rows=5000),
                    make_rule(test_fraction=0.25))
    return out, rep, pq.read_table(out / "saqa.parquet").to_pydict()


def test_horizons_are_sampled_per_state_and_clipped(generated):
    out, rep, t = generated
    seed = np.array(t["seed"]); coll = np.array(t["collection"])
    start, hor = np.array(t["start"]), np.array(t["horizon"])
    m = (coll == 0) & (seed == 0)
    assert hor.min() >= 0 and hor.max() <= 20
    assert ((start[m] + hor[m]) <= 40).all()  # clipped to the episode end (T = 40)
    pairs = {(int(s), int(h)) for s, h in zip(start[m], hor[m])}
    per_state = {}
    for s, h in pairs:
        per_state.setdefault(s, set()).add(h)
    assert set(per_state) == set(range(41))  # every state, the last one included
    assert all(len(v) == 4 for s, v in per_state.items() if 40 - s >= 3)
    assert per_state[40] == {0}
    assert any(0 in v for v in per_state.values())  # h = 0 is drawn too


def test_relative_families_never_at_horizon_zero(generated):
    _, _, t = generated
    fam, hor = np.array(t["family"]), np.array(t["horizon"])
    rel = np.isin(fam, [f for f, x in FAMILIES.items() if x.relative])
    assert rel.any() and (hor[rel] > 0).all()
    assert ((~rel) & (hor == 0)).any()


def test_every_row_matches_privileged_state(generated, colls):
    """Recompute answers and question texts from the raw states with the public single-query API."""
    _, _, t = generated
    rng = np.random.default_rng(1)
    idx = rng.choice(len(t["seed"]), size=1500, replace=False)
    stores = [TrajectoryStore(c) for c in colls]
    eps = {}
    n_h0_current = 0
    for r in idx:
        c, seed = t["collection"][r], t["seed"][r]
        if (c, seed) not in eps:
            eps[(c, seed)] = stores[c].load(seed, with_rgb=False)
        ep = eps[(c, seed)]
        names = ep.attrs["block_names"] if "block_names" in ep.attrs else ep.attrs["cube_names"]
        fam = get_family(t["family"][r])
        objs = [names[t["obj_a"][r]], names[t["obj_b"][r]]]
        slots = {}
        for k, s in enumerate(fam.object_slots()):
            slots[s] = objs[k]
        if fam.vocab_slot():
            slots[fam.vocab_slot()] = fam.vocab[t["slot_x"][r]]
        i, j = t["start"][r], t["start"][r] + t["horizon"][r]
        si = {k: v[i] for k, v in ep.states.items()}
        sj = {k: v[j] for k, v in ep.states.items()}
        assert answer_question(fam.name, slots, si, sj, names, template=t["template"][r]) == t["answer"][r]
        assert question_text(fam.name, slots, template=t["template"][r]) == t["question"][r]
        if t["horizon"][r] == 0 and not fam.relative:
            n_h0_current += 1  # horizon 0: the question is about S_i itself (si == sj)
    assert n_h0_current > 0
    for s in stores:
        s.close()


def test_rows_stream_in_row_groups_and_meta(generated, colls):
    out, rep, t = generated
    f = pq.ParquetFile(out / "saqa.parquet")
    assert f.metadata.num_rows == rep.rows == len(t["seed"])
    assert f.metadata.num_row_groups >= rep.rows // 5000  # flushed in chunks, never all at once
    meta = json.loads((out / "meta.json").read_text())
    assert meta["rows"] == rep.rows and meta["episodes"] == 12
    assert [c["path"] for c in meta["collections"]] == [str(Path(c).resolve()) for c in colls]
    assert meta["collections"][0]["config"]["env"] == "langtable"
    assert meta["options"]["seed"] == 0 and meta["split"]["rule"] == "fraction"
    assert sum(meta["rows_by_split"].values()) == rep.rows
    stats = json.loads((out / "stats.json").read_text())
    assert np.array(stats["counts"]).sum() == rep.rows
    assert not [p for p in os.listdir(out) if p.endswith(".partial")]
    # ~20 questions per (state, h > 0) for LangTable: 10 families x 2
    lt = np.array(t["collection"]) == 0
    per = len(np.array(t["seed"])[lt]) / len(set(zip(np.array(t["seed"])[lt], np.array(t["start"])[lt],
                                                      np.array(t["horizon"])[lt])))
    assert 15 < per <= 20


def test_same_seed_same_content_other_seed_differs(colls, tmp_path, generated):
    out0, _, t0 = generated
    opts = dict(horizons=4, max_horizon=20, chunk_rows=5000)
    make_saqa(list(colls), tmp_path / "again", SaqaOptions(seed=0, **opts), make_rule(test_fraction=0.25))
    a = pq.read_table(out0 / "saqa.parquet")
    b = pq.read_table(tmp_path / "again" / "saqa.parquet")
    assert a.equals(b)
    assert (out0 / "saqa.parquet").read_bytes() == (tmp_path / "again" / "saqa.parquet").read_bytes()
    make_saqa(list(colls), tmp_path / "other", SaqaOptions(seed=1, **opts), make_rule(test_fraction=0.25))
    assert not a.equals(pq.read_table(tmp_path / "other" / "saqa.parquet"))


def test_balance_option_moves_yes_rate_towards_half(colls, tmp_path, generated):
    _, _, t = generated
    make_saqa([colls[0]], tmp_path / "bal", SaqaOptions(balance=True), make_rule())
    b = pq.read_table(tmp_path / "bal" / "saqa.parquet").to_pydict()
    for fam in ("block_touching_block", "block_in_region", "peg_touching_block", "blocks_closer"):
        raw = np.array(t["answer"])[np.array(t["family"]) == fam].mean()
        bal = np.array(b["answer"])[np.array(b["family"]) == fam].mean()
        assert abs(bal - 0.5) < abs(raw - 0.5), (fam, raw, bal)
    # where both answers are usually available the yes-rate lands near 1/2
    for fam in ("block_touching_block", "block_in_region"):
        bal = np.array(b["answer"])[np.array(b["family"]) == fam].mean()
        assert 0.4 < bal < 0.6, (fam, bal)


def test_bad_inputs(tmp_path, colls):
    opts, rule = SaqaOptions(), make_rule()
    with pytest.raises(SwmctlError, match="no such collection folder"):
        make_saqa([tmp_path / "missing"], tmp_path / "o", opts, rule)
    (tmp_path / "plain").mkdir()
    with pytest.raises(SwmctlError, match="not a swmctl collection"):
        make_saqa([tmp_path / "plain"], tmp_path / "o", opts, rule)
    empty = tmp_path / "empty"
    empty.mkdir()
    save_manifest(empty, new_manifest({"env": "langtable", "ood": False}))
    with pytest.raises(SwmctlError, match="holds no episodes"):
        make_saqa([empty], tmp_path / "o", opts, rule)
    with pytest.raises(SwmctlError, match="at least one collection"):
        make_saqa([], tmp_path / "o", opts, rule)
    with pytest.raises(SwmctlError, match="twice"):
        make_saqa([colls[0], colls[0]], tmp_path / "o", opts, rule)
    with pytest.raises(SwmctlError, match="--horizons"):
        make_saqa([colls[0]], tmp_path / "o", SaqaOptions(horizons=0), rule)
    bad = write_collection(tmp_path / "corrupt", "langtable", [0, 1], steps=5)
    (bad / "shard_00000.hdf5").write_bytes(b"this is not hdf5" * 100)
    with pytest.raises(SwmctlError, match="cannot read"):
        make_saqa([bad], tmp_path / "o2", opts, rule)
    assert not (tmp_path / "o2" / "saqa.parquet").exists()  # nothing torn left behind
    assert not [p for p in (tmp_path / "o2").iterdir() if p.name.endswith(".partial")]
    other = write_collection(tmp_path / "wrongenv", "langtable", [0], steps=5)
    m = json.loads((other / MANIFEST).read_text())
    m["config"]["env"] = "mars"
    (other / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(SwmctlError, match="no question families"):
        make_saqa([other], tmp_path / "o3", opts, rule)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swmctl", "make-saqa", *args], capture_output=True, text=True,
                          timeout=120)


def test_cli_end_to_end_and_errors(colls, tmp_path):
    out = tmp_path / "cli"
    r = _cli(str(colls[0]), str(colls[1]), "--out", str(out), "--test-seeds", "6-7", "--no-progress")
    assert r.returncode == 2 and "different worlds" in r.stderr and not out.exists()  # one world per dataset
    r = _cli(str(colls[0]), "--out", str(out), "--test-seeds", "6-7", "--stats", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and "after balancing" in r.stdout and "block_touching_block" in r.stdout
    meta = json.loads((out / "meta.json").read_text())
    assert meta["split"] == {"rule": "seeds", "test_seeds": "6-7"}
    r = _cli("--stats", "--out", str(out), "--stats-split", "all")
    assert r.returncode == 0 and "block_moved" in r.stdout
    r = _cli(str(tmp_path / "nope"), "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "no such collection folder" in r.stderr
    r = _cli(str(colls[0]), "--out", str(tmp_path / "x"), "--test-seeds", "1-2", "--test-fraction", "0.2")
    assert r.returncode == 2 and "not both" in r.stderr
    r = _cli(str(colls[0]), "--out", str(tmp_path / "x"), "--test-seeds", "5-2")
    assert r.returncode == 2 and "end is below the start" in r.stderr
