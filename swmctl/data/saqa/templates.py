"""Question paraphrase templates: YAML files in ``templates/questions/``, one per world.

File format::

    world: langtable
    families:
      block_moved:
        - {text: "Did the {a} move?", polarity: positive}
        - {text: "Did the {a} stay still?", polarity: negative}

Every template states its polarity: ``positive`` means the answer is the family's predicate,
``negative`` that it is the predicate's negation. A template must use exactly its family's slots
(``{a}``, ``{b}``, ``{target}``, ``{direction}``, ``{region}``); the first template of a family
must be positive and is its canonical wording (what the planner's task specs ask).
"""

from __future__ import annotations

import os
import string
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

from swmctl.data.saqa.family import Family
from swmctl.errors import SwmctlError
from swmctl.utils.io import yaml_load

POLARITIES = {"positive": False, "negative": True}  # -> negated


@dataclass(frozen=True)
class Template:
    text: str
    negated: bool  # True: the answer is NOT the family's predicate

    def render(self, slot_text: dict[str, str]) -> str:
        return self.text.format(**slot_text)


def default_dir() -> Path:
    """``templates/questions`` of the swmctl checkout (override with $SWMCTL_QUESTION_TEMPLATES)."""
    env = os.environ.get("SWMCTL_QUESTION_TEMPLATES")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3] / "templates" / "questions"


def template_slots(text: str, where: str) -> set[str]:
    """The slot names a template uses; malformed braces are an error."""
    try:
        parts = list(string.Formatter().parse(text))
    except ValueError as e:
        raise SwmctlError(f"{where}: bad template {text!r}: {e}") from None
    slots: set[str] = set()
    for _, name, spec, conv in parts:
        if name is None:
            continue
        if name == "" or not name.isidentifier():
            raise SwmctlError(f"{where}: template {text!r} has a slot without a valid name ({{{name}}})")
        if spec or conv:
            raise SwmctlError(f"{where}: template {text!r}: slot {{{name}}} may not carry a format spec")
        slots.add(name)
    return slots


def parse_family_templates(family: Family, items: Any, where: str) -> tuple[Template, ...]:
    """Validate one family's template list."""
    if not isinstance(items, list) or not items:
        raise SwmctlError(f"{where}: family {family.name!r} needs a non-empty list of templates")
    out: list[Template] = []
    allowed = set(family.slots)
    for k, item in enumerate(items):
        at = f"{where}: {family.name}[{k}]"
        if not isinstance(item, dict) or "text" not in item:
            raise SwmctlError(f"{at}: each template is a mapping with 'text' and 'polarity'")
        pol = item.get("polarity")
        if pol not in POLARITIES:
            raise SwmctlError(f"{at}: polarity must be stated as 'positive' or 'negative', got {pol!r}")
        extra = set(item) - {"text", "polarity"}
        if extra:
            raise SwmctlError(f"{at}: unknown keys {sorted(extra)}")
        text = str(item["text"])
        used = template_slots(text, at)
        unknown = used - allowed
        if unknown:
            raise SwmctlError(f"{at}: template {text!r} uses unknown slot(s) "
                              f"{', '.join('{' + s + '}' for s in sorted(unknown))}; "
                              f"{family.name} has {', '.join('{' + s + '}' for s in family.slots)}")
        missing = allowed - used
        if missing:
            raise SwmctlError(f"{at}: template {text!r} does not mention "
                              f"{', '.join('{' + s + '}' for s in sorted(missing))}")
        out.append(Template(text, POLARITIES[pol]))
    if out[0].negated:
        raise SwmctlError(f"{where}: the first (canonical) template of {family.name} must be positive")
    return tuple(out)


def load_template_file(path: Path, families: dict[str, Family]) -> dict[str, tuple[Template, ...]]:
    """Load and validate one world's template file against the family registry."""
    try:
        doc = yaml_load(path.read_text())
    except OSError as e:
        raise SwmctlError(f"cannot read template file {path}: {e}") from None
    except yaml.YAMLError as e:
        raise SwmctlError(f"template file {path} is not valid YAML: {e}") from None
    if not isinstance(doc, dict) or "world" not in doc or not isinstance(doc.get("families"), dict):
        raise SwmctlError(f"{path}: expected a mapping with 'world' and 'families'")
    world = doc["world"]
    mine = {n: f for n, f in families.items() if f.world == world}
    if not mine:
        raise SwmctlError(f"{path}: unknown world {world!r}")
    out: dict[str, tuple[Template, ...]] = {}
    for name, items in doc["families"].items():
        fam = mine.get(name)
        if fam is None:
            raise SwmctlError(f"{path}: unknown {world} family {name!r}; known: {', '.join(mine)}")
        out[name] = parse_family_templates(fam, items, str(path))
    missing = set(mine) - set(out)
    if missing:
        raise SwmctlError(f"{path}: no templates for {', '.join(sorted(missing))}")
    return out


def load_templates(directory: Path, families: dict[str, Family]) -> dict[str, tuple[Template, ...]]:
    """Load every ``*.yaml`` of ``directory``; each world's families must all be covered."""
    directory = Path(directory)
    files = sorted(directory.glob("*.yaml"))
    if not files:
        raise SwmctlError(f"no question templates (*.yaml) in {directory}")
    out: dict[str, tuple[Template, ...]] = {}
    for p in files:
        for name, tpls in load_template_file(p, families).items():
            if name in out:
                raise SwmctlError(f"{p}: family {name!r} is defined twice")
            out[name] = tpls
    missing = sorted({f.world for n, f in families.items() if n not in out})
    if missing:
        raise SwmctlError(f"{directory} has no question templates for world(s) {', '.join(missing)} "
                          f"(expected {', '.join(w + '.yaml' for w in missing)})")
    return out


@lru_cache(maxsize=8)
def _cached(directory: str, families_key: tuple[str, ...]) -> dict[str, tuple[Template, ...]]:
    from swmctl.data.saqa.questions import FAMILIES

    return load_templates(Path(directory), FAMILIES)


def get_templates(directory: Path | None = None) -> dict[str, tuple[Template, ...]]:
    """Templates of every family (cached per folder)."""
    from swmctl.data.saqa.questions import FAMILIES

    return _cached(str(Path(directory) if directory else default_dir()), tuple(FAMILIES))
