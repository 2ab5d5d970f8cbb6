"""Template files: coverage of every family, slot checking, polarity, canonical wording."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from swmctl.data.saqa.generate import SaqaOptions, make_saqa
from swmctl.data.saqa.questions import FAMILIES
from swmctl.data.saqa.splits import make_rule
from swmctl.data.saqa.synthetic import write_collection
from swmctl.data.saqa.templates import default_dir, get_templates, load_templates
from swmctl.errors import SwmctlError


def test_every_family_has_enough_paraphrases():
    t = get_templates()
    assert set(t) == set(FAMILIES)
    for fam, tpls in t.items():
        assert len(tpls) >= 6, fam
        assert len({x.text for x in tpls}) == len(tpls), f"duplicate wording in {fam}"
        assert not tpls[0].negated
    for fam in ("block_touching_block", "peg_touching_block", "gripper_touching_cube", "cube_touching_cube"):
        assert len(t[fam]) >= 8, fam


def _copy_templates(tmp_path: Path) -> Path:
    d = tmp_path / "questions"
    shutil.copytree(default_dir(), d)
    return d


def _edit(d: Path, world: str, fn) -> None:
    p = d / f"{world}.yaml"
    doc = yaml.safe_load(p.read_text())
    fn(doc)
    p.write_text(yaml.safe_dump(doc))


def test_unknown_slot_is_a_clear_error(tmp_path):
    d = _copy_templates(tmp_path)
    _edit(d, "langtable", lambda doc: doc["families"]["block_moved"].append(
        {"text": "Did the {a} move past the {c}?", "polarity": "positive"}))
    with pytest.raises(SwmctlError, match=r"block_moved\[8\].*unknown slot\(s\) \{c\}"):
        load_templates(d, FAMILIES)


def test_unknown_slot_stops_generation(tmp_path):
    d = _copy_templates(tmp_path)
    _edit(d, "langtable", lambda doc: doc["families"]["blocks_closer"].insert(
        1, {"text": "Is the {a} nearer the {block}?", "polarity": "positive"}))
    coll = write_collection(tmp_path / "c", "langtable", [0, 1], steps=5)
    with pytest.raises(SwmctlError, match="unknown slot"):
        make_saqa([coll], tmp_path / "out", SaqaOptions(), make_rule(), templates_dir=d)
    assert not (tmp_path / "out" / "saqa.parquet").exists()


@pytest.mark.parametrize("item, match", [
    ({"text": "Did the {a} move?"}, "polarity must be stated"),
    ({"text": "Did the {a} move?", "polarity": "yes"}, "polarity must be stated"),
    ({"text": "Did it move?", "polarity": "positive"}, r"does not mention \{a\}"),
    ({"text": "Did the {} move?", "polarity": "positive"}, "without a valid name"),
    ({"text": "Did the {a!r} move?", "polarity": "positive"}, "format spec"),
    ({"text": "Did the {a move?", "polarity": "positive"}, "bad template"),
])
def test_bad_templates(tmp_path, item, match):
    d = _copy_templates(tmp_path)
    _edit(d, "langtable", lambda doc: doc["families"]["block_moved"].append(item))
    with pytest.raises(SwmctlError, match=match):
        load_templates(d, FAMILIES)


def test_canonical_template_must_be_positive(tmp_path):
    d = _copy_templates(tmp_path)
    _edit(d, "langtable", lambda doc: doc["families"]["block_moved"].insert(
        0, {"text": "Did the {a} stay still?", "polarity": "negative"}))
    with pytest.raises(SwmctlError, match="canonical"):
        load_templates(d, FAMILIES)


def test_missing_and_unknown_families(tmp_path):
    d = _copy_templates(tmp_path)
    _edit(d, "ogbench", lambda doc: doc["families"].pop("cube_on_cube"))
    with pytest.raises(SwmctlError, match="no templates for cube_on_cube"):
        load_templates(d, FAMILIES)
    d2 = _copy_templates(tmp_path / "x")
    _edit(d2, "ogbench", lambda doc: doc["families"].update({"cube_flying": [{"text": "?", "polarity": "positive"}]}))
    with pytest.raises(SwmctlError, match="unknown ogbench family 'cube_flying'"):
        load_templates(d2, FAMILIES)
    (tmp_path / "empty").mkdir()
    with pytest.raises(SwmctlError, match="no question templates"):
        load_templates(tmp_path / "empty", FAMILIES)
