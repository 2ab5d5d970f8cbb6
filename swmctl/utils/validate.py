"""Range checks of numbers given on the command line or in files: one line naming the option.

Every check raises :class:`~swmctl.errors.SwmctlError`; ``name`` is what the user typed
(``--max-minutes``, ``lr``, ``episodes/seed_3.json: plans``) so the message points at it.
"""

from __future__ import annotations

import math
from typing import Any

from swmctl.errors import SwmctlError


def number(name: str, value: Any, *, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False, integer: bool = False) -> float | int:
    """``value`` as a finite number in [lo, hi] (``lo_open``: lo excluded); ``integer``: a whole number.

    Booleans and strings are not numbers (YAML reads ``fast`` as a string and ``yes`` as True).
    """
    what = "an integer" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:  # numpy scalars
            import numpy as np

            if isinstance(value, np.generic) and value.dtype.kind in "iuf":
                value = value.item()
            else:
                raise TypeError
        except TypeError:
            raise SwmctlError(f"{name} must be {what}, got {value!r}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise SwmctlError(f"{name} must be a finite number, got {value}")
    if integer:
        if isinstance(value, float):
            if not value.is_integer():
                raise SwmctlError(f"{name} must be an integer, got {value}")
            value = int(value)
    if lo is not None and (value < lo or (lo_open and value == lo)):
        bound = f"> {lo:g}" if lo_open else f">= {lo:g}"
        raise SwmctlError(f"{name} must be {bound}, got {value}")
    if hi is not None and value > hi:
        raise SwmctlError(f"{name} must be <= {hi:g}, got {value}")
    return value


def count(name: str, value: Any, minimum: int = 1) -> int:
    """A whole number >= ``minimum`` (a count of steps, seeds, samples...)."""
    return int(number(name, value, lo=minimum, integer=True))


def positive(name: str, value: Any) -> float:
    """A finite number > 0 (a learning rate, a budget in minutes)."""
    return float(number(name, value, lo=0, lo_open=True))


def fraction(name: str, value: Any, *, open_low: bool = False) -> float:
    """A probability in [0, 1] (``open_low``: 0 excluded)."""
    return float(number(name, value, lo=0, hi=1, lo_open=open_low))


def seed(name: str, value: Any) -> int:
    """A random seed: a whole number in [0, 2**32 - 1] (numpy refuses negative seeds)."""
    return int(number(name, value, lo=0, hi=2**32 - 1, integer=True))


def optional(check: Any, name: str, value: Any, *args: Any, **kwargs: Any) -> Any:
    """``check(name, value, ...)`` unless ``value`` is None (an option left at its default)."""
    return None if value is None else check(name, value, *args, **kwargs)
