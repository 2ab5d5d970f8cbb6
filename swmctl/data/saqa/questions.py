"""The family registry and the two functions the planner and tests share:
:func:`question_text` (family + slots -> canonical question) and :func:`answer_question`
(family + slots + two states -> the answer from privileged state).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from swmctl.data.saqa import families_langtable, families_ogbench
from swmctl.data.saqa.family import Combos, Family
from swmctl.errors import SwmctlError

FAMILIES: dict[str, Family] = {f.name: f for f in families_langtable.FAMILIES + families_ogbench.FAMILIES}


@dataclass(frozen=True)
class WorldInfo:
    name: str
    names_attr: str  # episode attr with the object names (axis-1 order of the states)
    state_keys: tuple[str, ...]  # the states the predicates read
    object_text: Callable[[str], str]  # "red_moon" -> "red moon"


def _lt_text(name: str) -> str:
    return name.replace("_", " ").strip()


def _og_text(name: str) -> str:
    n = name.replace("_", " ").strip()
    return n if n.endswith(" cube") else f"{n} cube"


WORLDS: dict[str, WorldInfo] = {
    "langtable": WorldInfo("langtable", "block_names", families_langtable.STATE_KEYS, _lt_text),
    "ogbench": WorldInfo("ogbench", "cube_names", families_ogbench.STATE_KEYS, _og_text),
}


def families_of(world: str) -> list[Family]:
    if world not in WORLDS:
        raise SwmctlError(f"unknown world {world!r}: choose one of {', '.join(WORLDS)}")
    return [f for f in FAMILIES.values() if f.world == world]


def get_family(name: str) -> Family:
    fam = FAMILIES.get(name)
    if fam is None:
        raise SwmctlError(f"unknown question family {name!r}; known: {', '.join(FAMILIES)}")
    return fam


def _object_index(fam: Family, slot: str, value: str, names: Sequence[str]) -> int:
    text = WORLDS[fam.world].object_text
    want = text(str(value)).lower()
    for k, n in enumerate(names):
        if text(n).lower() == want:
            return k
    raise SwmctlError(f"{fam.name}: slot {{{slot}}}={value!r} is not one of the objects "
                      f"{', '.join(text(n) for n in names)}")


def _vocab_index(fam: Family, slot: str, value: str) -> int:
    v = str(value).strip().lower()
    for k, (key, txt) in enumerate(zip(fam.vocab, fam.vocab_text)):
        if v in (key, txt, key.replace("_", " ")):
            return k
    raise SwmctlError(f"{fam.name}: slot {{{slot}}}={value!r} is not one of {', '.join(fam.vocab)}")


def _check_slots(fam: Family, slots: Mapping[str, Any]) -> None:
    got, want = set(slots), set(fam.slots)
    if got != want:
        raise SwmctlError(f"{fam.name} takes slots {', '.join('{' + s + '}' for s in fam.slots)}, "
                          f"got {', '.join('{' + s + '}' for s in sorted(got)) or 'none'}")


def slot_text(fam: Family, slots: Mapping[str, Any], names: Sequence[str] | None = None) -> dict[str, str]:
    """How each slot value reads in a question ("red_moon" -> "red moon", "left_of" -> "to the left of")."""
    _check_slots(fam, slots)
    out: dict[str, str] = {}
    for s, v in slots.items():
        if s in fam.object_slots():
            if names is not None:
                v = names[_object_index(fam, s, v, names)]
            out[s] = WORLDS[fam.world].object_text(str(v))
        else:
            out[s] = fam.vocab_text[_vocab_index(fam, s, v)]
    return out


def question_text(family: str, slots: Mapping[str, Any], template: int = 0,
                  templates_dir: Path | None = None) -> str:
    """The question of ``family`` with ``slots``; template 0 is the canonical (planner) wording.

    >>> question_text("peg_touching_block", {"target": "red_moon"})
    'Is the robotic peg touching the red moon?'
    """
    from swmctl.data.saqa.templates import get_templates

    fam = get_family(family)
    tpls = get_templates(templates_dir)[fam.name]
    if not 0 <= template < len(tpls):
        raise SwmctlError(f"{fam.name} has templates 0-{len(tpls) - 1}, not {template}")
    return tpls[template].render(slot_text(fam, slots))


def combo_for(fam: Family, slots: Mapping[str, Any], names: Sequence[str]) -> Combos:
    """The one slot combination that ``slots`` names."""
    _check_slots(fam, slots)
    obj = [_object_index(fam, s, slots[s], names) for s in fam.object_slots()]
    vs = fam.vocab_slot()
    x = _vocab_index(fam, vs, slots[vs]) if vs else -1
    a = obj[0] if obj else -1
    b = obj[1] if len(obj) > 1 else -1
    if a >= 0 and a == b:
        raise SwmctlError(f"{fam.name}: {{a}} and {{b}} name the same object {slots[fam.object_slots()[0]]!r}")
    return Combos(np.array([a]), np.array([b]), np.array([x]))


def answer_question(family: str, slots: Mapping[str, Any], state_i: Mapping[str, Any],
                    state_j: Mapping[str, Any], names: Sequence[str], template: int | None = None,
                    templates_dir: Path | None = None) -> bool:
    """Answer a question from privileged state.

    ``state_i``/``state_j`` map state keys (``peg_xy``, ``block_xy``, ...) to ONE time step each:
    ``S_i`` before the actions and ``S_j`` after them (pass the same state twice for h = 0).
    Current-state families read ``state_j``; relative ones compare the two. ``names`` are the
    world's object names in state order (the episode's ``block_names`` / ``cube_names``).
    With ``template=None`` the family's predicate is returned (the canonical, positive wording);
    with a template index its polarity is applied.
    """
    fam = get_family(family)
    combo = combo_for(fam, slots, names)
    keys = WORLDS[fam.world].state_keys
    try:
        states = {k: np.stack([np.asarray(state_i[k]), np.asarray(state_j[k])]) for k in keys}
    except KeyError as e:
        raise SwmctlError(f"{fam.name}: the state lacks {e.args[0]!r} (needs {', '.join(keys)})") from None
    pred, _ = fam.fn(states, np.array([0]), np.array([1]), combo)
    ans = bool(pred[0, 0])
    if template is not None:
        from swmctl.data.saqa.templates import get_templates

        ans ^= get_templates(templates_dir)[fam.name][template].negated
    return ans
