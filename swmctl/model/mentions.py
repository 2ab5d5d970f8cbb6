"""Which objects a question names, in order of mention (the targets of the model's role queries).

Used at training time only: the role queries' attention positions are supervised with the image
positions of the objects the question names (see docs/world-model.md). Inference never needs it.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

ROBOT = -1  # index used for the robot (peg / gripper)
_ROBOT_WORDS = re.compile(r"\b(?:robotic (?:peg|gripper|arm)|robot's (?:peg|gripper|grip)|robot arm|robot|peg|gripper)\b")


def object_mentions(question: str, names: Sequence[str]) -> list[int]:
    """Indices into ``names`` (display names such as "red moon", or "red_moon") of the objects a
    question names, first mention first; the robot is :data:`ROBOT`. Each object appears once."""
    q = question.lower()
    hits: list[tuple[int, int]] = []
    for i, name in enumerate(names):
        m = re.search(rf"\b{re.escape(name.replace('_', ' ').lower())}\b", q)
        if m:
            hits.append((m.start(), i))
    r = _ROBOT_WORDS.search(q)
    if r:
        hits.append((r.start(), ROBOT))
    return [i for _, i in sorted(hits)]
