"""Typed job parameters: a dataclass per method, filled from `job.params`.

Unknown keys and wrong types are a bad job spec (exit 2, never retried), so
a typo in an experiment file fails at once instead of being ignored.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, TypeVar

from .protocol import BadSpec

T = TypeVar("T")


def parse(cls: type[T], params: dict[str, Any], where: str = "params", base: T | None = None) -> T:
    """`params` applied over `base` (default: `cls()`). A nested mapping
    applies over the field's own default, so a method that defaults
    `train.epochs` to 1000 keeps it when a file sets only `train.batch`."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(params) - set(fields))
    if unknown:
        raise BadSpec(f"unknown {where}: {', '.join(unknown)}; known: {', '.join(sorted(fields))}")
    hints = typing.get_type_hints(cls)
    base = cls() if base is None else base
    values = {}
    for name, value in params.items():
        hint, here = hints[name], f"{where}.{name}"
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise BadSpec(f"{here}: expected a mapping, got {value!r}")
            values[name] = parse(hint, value, here, getattr(base, name))
        else:
            values[name] = _coerce(value, hint, here)
    return dataclasses.replace(base, **values)


def _coerce(value: Any, hint: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if origin is typing.Literal:
        choices = typing.get_args(hint)
        if value not in choices or isinstance(value, bool) != isinstance(choices[0], bool):
            raise BadSpec(f"{where}: {value!r}; use {', '.join(map(str, choices))}")
        return value
    if origin is list:
        (inner,) = typing.get_args(hint)
        if not isinstance(value, list):
            raise BadSpec(f"{where}: expected a list, got {value!r}")
        return [_coerce(v, inner, f"{where}[{i}]") for i, v in enumerate(value)]
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise BadSpec(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise BadSpec(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise BadSpec(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise BadSpec(f"{where}: expected a string, got {value!r}")
        return value
    return value
