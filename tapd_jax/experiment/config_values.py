"""One config value as a YAML file or the command line gives it, checked against its field's type
and normalised: booleans, integers, numbers, strings, lists (held as tuples) and game -> number
mappings (held as tuples of pairs, so a Config stays hashable). Errors are `ValueError`s of one
line naming the key; `config` raises them as ConfigError."""

from __future__ import annotations

import math
import typing
from typing import Any

# a mapping of names to numbers (task_env_steps_progress), held as ((name, number), ...)
Pairs = tuple[tuple[str, float], ...]


def type_name(kind: Any, may_be_empty: bool = False) -> str:
    if kind == Pairs:
        return "a mapping of games to numbers"
    if typing.get_origin(kind) is tuple:
        return (
            f"a {'' if may_be_empty else 'non-empty '}list of {typing.get_args(kind)[0].__name__}"
        )
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}[kind]


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"config key '{key}': expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"config key '{key}': must be a finite number, got {value!r}")
    return float(value)


def check(key: str, kind: Any, value: Any, *, may_be_empty: bool = False) -> Any:
    """The value normalised to `kind`, or ValueError."""
    if kind in (int, float) and isinstance(value, str):
        value = parse(key, kind, value)  # YAML 1.1 reads 1e-5 and 2.5e6 as strings
    bad = ValueError(f"config key '{key}': expected {type_name(kind, may_be_empty)}, got {value!r}")
    if kind is bool or kind is str:
        if not isinstance(value, kind):
            raise bad
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if kind is float:
        return _number(key, value)
    if kind == Pairs:
        if isinstance(value, (list, tuple)) and all(isinstance(p, (list, tuple)) for p in value):
            value = dict(value)  # a Config's own pairs
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise bad
        return tuple((k, _number(key, v)) for k, v in value.items())
    (item,) = {a for a in typing.get_args(kind) if a is not Ellipsis}  # tuple[X, ...]
    if isinstance(value, str) or not isinstance(value, (list, tuple)):
        raise bad
    if not value and not may_be_empty:
        raise bad
    if item is float:
        return tuple(_number(key, v) for v in value)
    if any(isinstance(v, bool) or not isinstance(v, item) for v in value):
        raise bad
    return tuple(value)


def _scalar(key: str, kind: Any, s: str) -> Any:
    s = s.strip()
    if kind is bool:
        if s.lower() in ("true", "1", "yes"):
            return True
        if s.lower() in ("false", "0", "no"):
            return False
        raise ValueError(f"config key '{key}': expected true or false, got {s!r}")
    if kind is int:
        try:
            f = float(s)
        except ValueError:
            raise ValueError(f"config key '{key}': expected an integer, got {s!r}") from None
        if not f.is_integer():
            raise ValueError(f"config key '{key}': expected an integer, got {s!r}")
        return int(f)
    if kind is float:
        try:
            return float(s)
        except ValueError:
            raise ValueError(f"config key '{key}': expected a number, got {s!r}") from None
    return s


def parse(key: str, kind: Any, text: str) -> Any:
    """A command-line string as `kind`: lists comma-separated, mappings as name=number,..."""
    if kind == Pairs:
        pairs = [p.split("=", 1) for p in text.split(",") if p.strip()]
        if any(len(p) != 2 for p in pairs):
            raise ValueError(f"config key '{key}': expected game=number,..., got {text!r}")
        return {name.strip(): _scalar(key, float, v) for name, v in pairs}
    if typing.get_origin(kind) is tuple:
        item = typing.get_args(kind)[0]
        return tuple(_scalar(key, item, part) for part in text.split(",") if part.strip())
    return _scalar(key, kind, text)


def plain(kind: Any, value: Any) -> Any:
    """The value as a YAML file holds it (lists, mappings)."""
    if kind == Pairs:
        return dict(value)
    return list(value) if isinstance(value, tuple) else value
