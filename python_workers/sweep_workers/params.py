"""Typed job parameters: a dataclass per method, filled from `job.params`.

Unknown keys, wrong types and numbers outside a field's `Range` are a bad
job spec (exit 2, never retried), so a typo in an experiment file fails at
once instead of being ignored — or, for `batch_size: 0`, instead of failing
deep inside torch after the stages before it ran for hours. `schema.py`
exports the same rules for `sweep plan`.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Annotated, Any, TypeVar

from .protocol import BadSpec

T = TypeVar("T")


@dataclasses.dataclass(frozen=True)
class Range:
    """The numbers a field takes, written into its type
    (`Annotated[int, Range(min=1)]`); `min_open` and `max_open` leave the
    end itself out (a learning rate is > 0)."""

    min: float | None = None
    max: float | None = None
    min_open: bool = False
    max_open: bool = False

    def admits(self, x: float) -> bool:
        above = self.min is None or (x > self.min if self.min_open else x >= self.min)
        below = self.max is None or (x < self.max if self.max_open else x <= self.max)
        return above and below and not math.isnan(x)

    def words(self) -> str:
        """As the error says it: "at least 1", "between 0 and 1", "> 0",
        "at least 0 and < 1" (`Field::admits` in sweep's config/params.rs
        says it the same way)."""
        low = None if self.min is None else f"{'>' if self.min_open else 'at least'} {self.min:g}"
        high = None if self.max is None else f"{'<' if self.max_open else 'at most'} {self.max:g}"
        if low and high and not (self.min_open or self.max_open):
            return f"between {self.min:g} and {self.max:g}"
        return " and ".join(w for w in (low, high) if w)


# The ranges most fields share. A field whose special values (SB3's
# `gradient_steps: -1`) fall outside these writes its own `Range`.
Count = Annotated[int, Range(min=1)]
"""How many of something, at least one (a batch, a width, an interval)."""
Steps = Annotated[int, Range(min=0)]
"""A number of steps, updates or episodes that may be zero."""
Fraction = Annotated[float, Range(min=0, max=1)]
"""A probability, a share or a discount."""
Positive = Annotated[float, Range(min=0, min_open=True)]
"""A learning rate or another strictly positive scale."""
NonNegative = Annotated[float, Range(min=0)]
"""A weight or coefficient where 0 switches the term off."""


def unwrap(hint: Any) -> tuple[Any, Range | None]:
    """A type hint without its `Annotated` range, and the range."""
    if typing.get_origin(hint) is Annotated:
        base, *extras = typing.get_args(hint)
        return base, next((e for e in extras if isinstance(e, Range)), None)
    return hint, None


def parse(cls: type[T], params: dict[str, Any], where: str = "params", base: T | None = None) -> T:
    """`params` applied over `base` (default: `cls()`). A nested mapping
    applies over the field's own default, so a method that defaults
    `train.epochs` to 1000 keeps it when a file sets only `train.batch`."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(params) - set(fields))
    if unknown:
        raise BadSpec(f"unknown {where}: {', '.join(unknown)}; known: {', '.join(sorted(fields))}")
    hints = typing.get_type_hints(cls, include_extras=True)
    base = cls() if base is None else base
    values = {}
    for name, value in params.items():
        hint, here = unwrap(hints[name])[0], f"{where}.{name}"
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise BadSpec(f"{here}: expected a mapping, got {value!r}")
            values[name] = parse(hint, value, here, getattr(base, name))
        else:
            values[name] = _coerce(value, hints[name], here)
    return dataclasses.replace(base, **values)


def _coerce(value: Any, hint: Any, where: str) -> Any:
    hint, bounds = unwrap(hint)
    value = _coerce_type(value, hint, where)
    if bounds is not None and not bounds.admits(value):
        raise BadSpec(f"{where}: {value!r}; must be {bounds.words()}")
    return value


def _coerce_type(value: Any, hint: Any, where: str) -> Any:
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
