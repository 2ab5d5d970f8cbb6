"""Every family's predicate and every template's polarity, on hand-built states."""

from __future__ import annotations

import re

import numpy as np
import pytest

from swmctl.data.saqa.family import Combos
from swmctl.data.saqa.questions import FAMILIES, answer_question, get_family, question_text
from swmctl.data.saqa.synthetic import LT_TRAIN, OG_NAMES
from swmctl.data.saqa.templates import get_templates
from swmctl.errors import SwmctlError

RED, BLUE, GREEN = "red_moon", "blue_cube", "green_star"


def lt_state(peg=(0.5, 0.25), **blocks: tuple[float, float]) -> dict[str, np.ndarray]:
    """Peg plus 8 blocks parked far apart on a grid; keyword args move named blocks."""
    xy = np.array([(0.2 + 0.12 * (k % 4), -0.25 + 0.1 * (k // 4) * 5) for k in range(8)], dtype=np.float32)
    for name, p in blocks.items():
        xy[LT_TRAIN.index(name)] = p
    return {"peg_xy": np.array(peg, np.float32), "block_xy": xy}


def og_state(gripper=(0.5, 0.0, 0.2), grasped=(), touching=(), cube_touch=(), **cubes) -> dict[str, np.ndarray]:
    pos = np.array([(0.35 + 0.1 * k, -0.2 + 0.1 * k, 0.02) for k in range(4)], np.float32)
    for name, p in cubes.items():
        pos[OG_NAMES.index(name)] = p
    g = np.zeros(4, bool)
    g[[OG_NAMES.index(n) for n in grasped]] = True
    t = np.zeros(4, bool)
    t[[OG_NAMES.index(n) for n in touching]] = True
    ct = np.zeros((4, 4), bool)
    for a, b in cube_touch:  # one direction only: the predicate must treat contacts as symmetric
        ct[OG_NAMES.index(a), OG_NAMES.index(b)] = True
    return {"gripper_pos": np.array(gripper, np.float32), "cube_pos": pos, "grasped": g,
            "gripper_touching": t, "cube_touching": ct}


def lt(family: str, slots: dict, si, sj=None) -> bool:
    return answer_question(family, slots, si, si if sj is None else sj, LT_TRAIN)


def og(family: str, slots: dict, si, sj=None) -> bool:
    return answer_question(family, slots, si, si if sj is None else sj, OG_NAMES)


# --- LangTable ----------------------------------------------------------------------------------


def test_block_touching_block():
    s = {"a": RED, "b": BLUE}
    assert lt("block_touching_block", s, lt_state(red_moon=(0.3, 0.0), blue_cube=(0.34, 0.0)))
    assert not lt("block_touching_block", s, lt_state(red_moon=(0.3, 0.0), blue_cube=(0.36, 0.0)))
    # current-state family: only S_j matters
    assert lt("block_touching_block", s, lt_state(), lt_state(red_moon=(0.3, 0.0), blue_cube=(0.3, 0.03)))


def test_peg_touching_block():
    s = {"target": RED}
    assert lt("peg_touching_block", s, lt_state(peg=(0.33, 0.0), red_moon=(0.3, 0.0)))
    assert not lt("peg_touching_block", s, lt_state(peg=(0.37, 0.0), red_moon=(0.3, 0.0)))


def test_block_in_region():
    center = lt_state(red_moon=(0.35, 0.0))
    assert lt("block_in_region", {"a": RED, "region": "center"}, center)
    assert not lt("block_in_region", {"a": RED, "region": "top_left"}, center)
    corner = lt_state(red_moon=(0.13, -0.29))  # small x is the top of the image, -y the left
    assert lt("block_in_region", {"a": RED, "region": "top_left"}, corner)
    assert not lt("block_in_region", {"a": RED, "region": "bottom_right"}, corner)
    # the centre anchor uses 0.1 m, the others 0.115 m
    assert not lt("block_in_region", {"a": RED, "region": "center"}, lt_state(red_moon=(0.35, 0.105)))
    assert lt("block_in_region", {"a": RED, "region": "bottom"}, lt_state(red_moon=(0.575 - 0.11, 0.0)))


def test_peg_direction_of_block():
    s_up = lt_state(peg=(0.25, 0.0), red_moon=(0.35, 0.0))  # peg at smaller x: above in the image
    assert lt("peg_direction_of_block", {"target": RED, "direction": "above"}, s_up)
    assert not lt("peg_direction_of_block", {"target": RED, "direction": "below"}, s_up)
    assert not lt("peg_direction_of_block", {"target": RED, "direction": "left_of"}, s_up)
    s_left = lt_state(peg=(0.35, -0.1), red_moon=(0.35, 0.0))
    assert lt("peg_direction_of_block", {"target": RED, "direction": "left_of"}, s_left)
    assert not lt("peg_direction_of_block", {"target": RED, "direction": "right_of"}, s_left)


def test_direction_on_sector_edge_is_not_asked():
    fam = get_family("peg_direction_of_block")
    s = lt_state(peg=(0.25, -0.1), red_moon=(0.35, 0.0))  # exactly 45 deg between up and left
    st = {k: v[None] for k, v in s.items()}
    c = Combos(np.array([0, 0]), np.array([-1, -1]), np.array([0, 2]))
    _, valid = fam.fn(st, np.array([0]), np.array([0]), c)
    assert not valid.any()


def test_block_direction_of_block_nearby_only():
    near = lt_state(red_moon=(0.35, 0.08), blue_cube=(0.35, 0.0))
    assert lt("block_direction_of_block", {"a": RED, "b": BLUE, "direction": "right_of"}, near)
    assert not lt("block_direction_of_block", {"a": RED, "b": BLUE, "direction": "left_of"}, near)
    assert lt("block_direction_of_block", {"a": BLUE, "b": RED, "direction": "left_of"}, near)
    fam = get_family("block_direction_of_block")
    far = lt_state(red_moon=(0.35, 0.25), blue_cube=(0.35, -0.05))
    st = {k: v[None] for k, v in far.items()}
    c = Combos(np.array([LT_TRAIN.index(RED)]), np.array([LT_TRAIN.index(BLUE)]), np.array([3]))
    pred, valid = fam.fn(st, np.array([0]), np.array([0]), c)
    assert pred[0, 0] and not valid[0, 0]  # true, but too far apart to be asked


def test_block_moved_direction():
    a = lt_state(red_moon=(0.35, 0.0))
    up = lt_state(red_moon=(0.30, 0.0))
    f = "block_moved_direction"
    assert lt(f, {"a": RED, "direction": "up"}, a, up)
    assert not lt(f, {"a": RED, "direction": "down"}, a, up)
    assert not lt(f, {"a": RED, "direction": "up_left"}, a, up)  # 45 deg > 30 deg
    assert not lt(f, {"a": RED, "direction": "up"}, a, lt_state(red_moon=(0.32, 0.0)))  # 0.03 < 0.04
    diag = lt_state(red_moon=(0.31, -0.04))
    assert lt(f, {"a": RED, "direction": "up_left"}, a, diag)
    assert not lt(f, {"a": RED, "direction": "up"}, a, diag)
    assert not lt(f, {"a": RED, "direction": "up"}, a, a)


def test_block_moved_and_its_negative_wordings():
    a, moved, still = lt_state(red_moon=(0.35, 0.0)), lt_state(red_moon=(0.35, 0.05)), lt_state(red_moon=(0.35, 0.03))
    tpls = get_templates()["block_moved"]
    stay = next(k for k, t in enumerate(tpls) if t.text == "Did the {a} stay still?")
    assert lt("block_moved", {"a": RED}, a, moved)
    assert not lt("block_moved", {"a": RED}, a, still)
    # The authors' generator had this inverted: "did it stay still?" must be no when it moved.
    assert answer_question("block_moved", {"a": RED}, a, moved, LT_TRAIN, template=stay) is False
    assert answer_question("block_moved", {"a": RED}, a, still, LT_TRAIN, template=stay) is True


def test_peg_moved_direction():
    f = "peg_moved_direction"
    a, b = lt_state(peg=(0.4, 0.0)), lt_state(peg=(0.4, 0.06))
    assert lt(f, {"direction": "right"}, a, b)
    assert not lt(f, {"direction": "left"}, a, b)
    assert lt(f, {"direction": "left"}, b, a)


def test_blocks_closer():
    f, s = "blocks_closer", {"a": RED, "b": BLUE}
    far = lt_state(red_moon=(0.35, 0.0), blue_cube=(0.35, 0.2))
    assert lt(f, s, far, lt_state(red_moon=(0.35, 0.0), blue_cube=(0.35, 0.1)))
    assert not lt(f, s, far, lt_state(red_moon=(0.35, 0.0), blue_cube=(0.35, 0.17)))  # shrank 0.03 only
    assert not lt(f, s, lt_state(red_moon=(0.35, 0.0), blue_cube=(0.35, 0.1)), far)


def test_peg_closer_to_block():
    f, s = "peg_closer_to_block", {"target": RED}
    a = lt_state(peg=(0.35, 0.2), red_moon=(0.35, 0.0))
    assert lt(f, s, a, lt_state(peg=(0.35, 0.1), red_moon=(0.35, 0.0)))
    assert not lt(f, s, a, lt_state(peg=(0.35, 0.17), red_moon=(0.35, 0.0)))
    assert not lt(f, s, lt_state(peg=(0.35, 0.1), red_moon=(0.35, 0.0)), a)


# --- OGBench -------------------------------------------------------------------------------------


def test_cube_grasped_and_gripper_touching():
    s = og_state(grasped=["red"], touching=["red", "blue"])
    assert og("cube_grasped", {"a": "red"}, s)
    assert not og("cube_grasped", {"a": "blue"}, s)
    assert og("gripper_touching_cube", {"target": "blue cube"}, s)
    assert not og("gripper_touching_cube", {"target": "green"}, s)


def test_cube_touching_cube_is_symmetric():
    s = og_state(cube_touch=[("red", "blue")])
    assert og("cube_touching_cube", {"a": "red", "b": "blue"}, s)
    assert og("cube_touching_cube", {"a": "blue", "b": "red"}, s)
    assert not og("cube_touching_cube", {"a": "red", "b": "yellow"}, s)


def test_cube_on_cube():
    stacked = dict(red=(0.405, 0.0, 0.06), blue=(0.4, 0.0, 0.02))
    s = og_state(cube_touch=[("blue", "red")], **stacked)
    assert og("cube_on_cube", {"a": "red", "b": "blue"}, s)
    assert not og("cube_on_cube", {"a": "blue", "b": "red"}, s)
    assert not og("cube_on_cube", {"a": "red", "b": "blue"}, og_state(**stacked))  # no contact
    low = og_state(cube_touch=[("red", "blue")], red=(0.405, 0.0, 0.04), blue=(0.4, 0.0, 0.02))
    assert not og("cube_on_cube", {"a": "red", "b": "blue"}, low)  # dz 0.02 < 0.03
    aside = og_state(cube_touch=[("red", "blue")], red=(0.44, 0.0, 0.06), blue=(0.4, 0.0, 0.02))
    assert not og("cube_on_cube", {"a": "red", "b": "blue"}, aside)  # 0.04 m off-centre


def test_og_closer_families():
    a = og_state(gripper=(0.5, 0.2, 0.02), red=(0.5, 0.0, 0.02), blue=(0.5, -0.2, 0.02))
    b = og_state(gripper=(0.5, 0.1, 0.02), red=(0.5, 0.0, 0.02), blue=(0.5, -0.1, 0.02))
    c = og_state(gripper=(0.5, 0.17, 0.02), red=(0.5, 0.0, 0.02), blue=(0.5, -0.17, 0.02))
    assert og("gripper_closer_to_cube", {"target": "red"}, a, b)
    assert not og("gripper_closer_to_cube", {"target": "red"}, a, c)
    assert not og("gripper_closer_to_cube", {"target": "red"}, b, a)
    assert og("cube_closer_to_cube", {"a": "red", "b": "blue"}, a, b)
    assert not og("cube_closer_to_cube", {"a": "blue", "b": "red"}, a, c)


# --- shared ---------------------------------------------------------------------------------------


def test_relative_families_are_false_at_zero_horizon():
    s = lt_state(peg=(0.3, 0.0), red_moon=(0.3, 0.02))
    for f in ("blocks_closer", "peg_closer_to_block", "block_moved"):
        slots = {"a": RED, "b": BLUE} if f == "blocks_closer" else ({"target": RED} if "peg" in f else {"a": RED})
        assert not lt(f, slots, s, s)


_NEGATIVE_WORDS = re.compile(r"\b(apart|separated|away|outside|stay still|still in the same place|remain|"
                             r"fail|free of|clear of)\b")


def test_every_template_polarity_matches_its_wording():
    """A negative template must read as a negation and vice versa (guards the YAML's polarity labels)."""
    for fam, tpls in get_templates().items():
        for t in tpls:
            assert t.negated == bool(_NEGATIVE_WORDS.search(t.text)), (fam, t.text)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_polarity_flips_the_answer_on_constructed_states(family):
    """For every template: answer = predicate when positive, its negation when negative."""
    fam = get_family(family)
    if fam.world == "langtable":
        names = LT_TRAIN
        si = lt_state(peg=(0.3, 0.2), red_moon=(0.35, 0.0), blue_cube=(0.35, 0.2))
        sj = lt_state(peg=(0.35, 0.04), red_moon=(0.30, 0.0), blue_cube=(0.33, 0.04))
    else:
        names = OG_NAMES
        si = og_state(gripper=(0.5, 0.2, 0.1), red=(0.5, 0.0, 0.02), blue=(0.5, -0.2, 0.02))
        sj = og_state(gripper=(0.5, 0.0, 0.1), grasped=["red"], touching=["red"], cube_touch=[("red", "blue")],
                      red=(0.5, -0.005, 0.06), blue=(0.5, 0.0, 0.02))
    objs = {"a": names[0], "b": names[3] if fam.world == "langtable" else names[1], "target": names[0]}
    slots = {s: objs[s] if s in objs else fam.vocab[0] for s in fam.slots}
    pred = answer_question(family, slots, si, sj, names)
    for k, t in enumerate(get_templates()[family]):
        assert answer_question(family, slots, si, sj, names, template=k) == (pred != t.negated)


def test_task_spec_wordings_are_canonical():
    q = question_text
    assert q("peg_touching_block", {"target": "red moon"}) == "Is the robotic peg touching the red moon?"
    assert q("peg_closer_to_block", {"target": "red_moon"}) == "Is the robotic peg closer to the red moon?"
    assert q("block_touching_block", {"a": "red_moon", "b": "blue_cube"}) == "Is the red moon touching the blue cube?"
    assert q("blocks_closer", {"a": "red_moon", "b": "blue_cube"}) == "Are the red moon and the blue cube closer together?"
    assert q("cube_grasped", {"a": "red"}) == "Is the robot grasping the red cube?"
    assert q("cube_on_cube", {"a": "red", "b": "blue cube"}) == "Is the red cube on top of the blue cube?"
    assert q("gripper_touching_cube", {"target": "green"}) == "Is the robotic gripper touching the green cube?"
    assert q("gripper_closer_to_cube", {"target": "yellow"}) == "Is the robotic gripper closer to the yellow cube?"
    assert q("cube_touching_cube", {"a": "red", "b": "blue"}) == "Is the red cube touching the blue cube?"


def test_bad_queries_are_clear_errors():
    s = lt_state()
    with pytest.raises(SwmctlError, match="unknown question family"):
        answer_question("block_flying", {"a": RED}, s, s, LT_TRAIN)
    with pytest.raises(SwmctlError, match="not one of the objects"):
        answer_question("block_moved", {"a": "pink_cube"}, s, s, LT_TRAIN)
    with pytest.raises(SwmctlError, match="takes slots"):
        question_text("block_touching_block", {"a": RED})
    with pytest.raises(SwmctlError, match="not one of"):
        question_text("peg_direction_of_block", {"target": RED, "direction": "sideways"})
    with pytest.raises(SwmctlError, match="lacks"):
        answer_question("block_moved", {"a": RED}, {"peg_xy": s["peg_xy"]}, s, LT_TRAIN)
