"""Typed loading of configuration mappings into dataclasses: unknown keys and wrong types fail.

``load_dataclass(TrainConfig, {"lr": "fast"}, "train config cfg.yaml")`` raises one line
(``train config cfg.yaml: lr must be a number, got 'fast'``) instead of a traceback later.
The schema is the dataclass itself: its field type hints (``int``, ``float``, ``bool``, ``str``,
``X | None``, ``tuple[int, ...]``, ``tuple[float, float]``, ``dict[str, Any]``). Nested option
mappings without a dataclass (``model: {...}``) are checked against a mapping of defaults with
:func:`check_against_defaults`: their keys must be known and their values of the default's type.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import types
import typing
from typing import Any, Mapping, TypeVar

from swmctl.errors import SwmctlError

T = TypeVar("T")


def _type_name(tp: Any) -> str:
    if tp is int:
        return "an integer"
    if tp is float:
        return "a number"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    origin = typing.get_origin(tp)
    if origin in (tuple, list):
        return "a list"
    if origin is dict or tp is dict:
        return "a mapping"
    return getattr(tp, "__name__", str(tp))


def coerce(value: Any, tp: Any, name: str) -> Any:
    """``value`` checked against the type hint ``tp`` (ints are accepted for floats, lists for
    tuples); raises one line naming ``name``."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return coerce(value, a, name)
            except SwmctlError as e:
                errors.append(e)
        raise SwmctlError(f"{name} must be {' or '.join(_type_name(a) for a in args if a is not type(None))}"
                          f"{' or null' if type(None) in args else ''}, got {value!r}")
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise SwmctlError(f"{name} must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SwmctlError(f"{name} must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SwmctlError(f"{name} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise SwmctlError(f"{name} must be a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise SwmctlError(f"{name} must be a string, got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise SwmctlError(f"{name} must be a list, got {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise SwmctlError(f"{name} must be a list of {len(args)} values, got {list(value)!r}")
            items = [coerce(v, a, f"{name}[{i}]") for i, (v, a) in enumerate(zip(value, args))]
        else:
            elem = args[0] if args else Any
            items = [coerce(v, elem, f"{name}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise SwmctlError(f"{name} must be a mapping, got {value!r}")
        return dict(value)
    if dataclasses.is_dataclass(tp):
        return load_dataclass(tp, value, name)
    return value  # a type this schema does not describe: the dataclass's own check() decides


def load_dataclass(cls: type[T], data: Any, where: str, noun: str = "config") -> T:
    """An instance of the dataclass ``cls`` from the mapping ``data``: every key must be a field
    and every value of the field's type. ``where`` names the file (and section) in errors."""
    if not isinstance(data, Mapping):
        raise SwmctlError(f"{where} must be a mapping of options, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(str(k) for k in set(data) - known)
    if unknown:
        raise SwmctlError(f"{where}: unknown {noun} option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    kw = {k: coerce(v, hints[k], f"{where}: {k}") for k, v in data.items()}
    return cls(**kw)


def check_against_defaults(data: Any, defaults: Mapping[str, Any], where: str, noun: str = "model") -> dict[str, Any]:
    """Check an option mapping against ``defaults`` (name -> default value): unknown keys fail,
    and each value must have its default's type (a number for a float, a list for a list)."""
    if not isinstance(data, Mapping):
        raise SwmctlError(f"{where} must be a mapping of options, got {data!r}")
    unknown = sorted(str(k) for k in set(data) - set(defaults))
    if unknown:
        raise SwmctlError(f"{where}: unknown {noun} option(s) {', '.join(unknown)}; known: {', '.join(sorted(defaults))}")
    out = {}
    for k, v in data.items():
        d = defaults[k]
        tp = Any if d is None else list[type(d[0])] if isinstance(d, (list, tuple)) and d else \
            list if isinstance(d, (list, tuple)) else type(d)
        out[k] = coerce(v, tp, f"{where}: {k}")
        if isinstance(d, tuple):
            out[k] = tuple(out[k])
    return out


def init_defaults(cls: type) -> dict[str, Any]:
    """The keyword defaults of ``cls.__init__`` (for config classes that are not dataclasses)."""
    sig = inspect.signature(cls.__init__)
    return {n: p.default for n, p in sig.parameters.items()
            if p.default is not inspect.Parameter.empty and p.kind is p.POSITIONAL_OR_KEYWORD}


def with_context(check: Any, where: str) -> None:
    """Run ``check()``; its one-line error gains ``where`` (the file) in front, once."""
    try:
        check()
    except SwmctlError as e:
        msg = str(e)
        raise SwmctlError(msg if msg.startswith(where) else f"{where}: {msg}") from None
