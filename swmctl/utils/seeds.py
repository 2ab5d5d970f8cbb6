"""Parse seed specifications such as ``0-9,20,30-35``."""

from __future__ import annotations

import re

from swmctl.errors import SwmctlError

_PART = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")
MAX_SEEDS = 10_000_000


def parse_seed_spec(spec: str) -> list[int]:
    """Return the sorted, de-duplicated seeds of a spec.

    A spec is a comma-separated list of non-negative integers and inclusive ranges ``a-b``
    (``0-300`` is 301 seeds, as in the paper's "seeds 0-300").
    """
    if spec is None or not str(spec).strip():
        raise SwmctlError("empty seed spec: give seeds like '0-9,20,30-35'")
    seeds: set[int] = set()
    for part in str(spec).split(","):
        m = _PART.match(part)
        if not m:
            raise SwmctlError(f"bad seed range {part.strip()!r} in {spec!r}: use N or A-B with A <= B, e.g. '0-9,20'")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise SwmctlError(f"bad seed range {part.strip()!r} in {spec!r}: the end is below the start")
        if hi - lo + 1 + len(seeds) > MAX_SEEDS:
            raise SwmctlError(f"seed spec {spec!r} names more than {MAX_SEEDS} seeds")
        seeds.update(range(lo, hi + 1))
    return sorted(seeds)


def format_seed_spec(seeds: list[int]) -> str:
    """Compact inverse of :func:`parse_seed_spec` (``[0,1,2,5]`` -> ``"0-2,5"``)."""
    out: list[str] = []
    s = sorted(set(seeds))
    i = 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and s[j + 1] == s[j] + 1:
            j += 1
        out.append(str(s[i]) if i == j else f"{s[i]}-{s[j]}")
        i = j + 1
    return ",".join(out)
