"""The parameter schema of every job kind, exported for sweep's plan checks.

Each (stage, method) reads `job.params` into one dataclass (`params.parse`).
`export()` describes those dataclasses — names, types, nesting, defaults and
the choices of `Literal` fields — and `python -m sweep_workers schema`
writes that into `catalog.json`, so `sweep plan` rejects a typo or a wrong
type at its line in the experiment file before anything runs, instead of the
worker rejecting it (exit 2) hours into a sweep. A test fails when the
file is out of date.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import typing
from pathlib import Path
from typing import Any

from . import params

# (stage, method) -> "module:Class", the class `run` parses `job.params`
# into; `collect` runs no method. Checked against each module's `run` by
# `tests/test_schema.py`.
PARAMS: dict[str, str] = {
    "collect": "stages.collect:CollectParams",
    "train/env_reward": "methods.env_reward:EnvRewardParams",
    "train/r4": "methods.r4:R4Params",
    "train/rbrl": "methods.rbrl:RbRLParams",
    "train/pebble": "methods.pebble:PebbleParams",
    "train/surf": "methods.surf:SurfParams",
    "train/qpa": "methods.qpa:QpaParams",
    "train/r4_online": "methods.r4_online:R4OnlineParams",
    "train/rbrl_online": "methods.rbrl_online:RbRLOnlineParams",
}


def params_class(key: str) -> type:
    module, name = PARAMS[key].split(":")
    return getattr(importlib.import_module(f".{module}", __package__), name)


def describe_type(hint: Any, default: Any = None) -> dict[str, Any]:
    """A JSON description of a field's type: `{"type": int|float|bool|str|
    list|object|any}`, with `items`, `fields` or `choices` where they apply.
    A nested dataclass is described with `default`'s values: a method may
    default a nested field differently from the nested class (SURF's
    `train.epochs`)."""
    hint, bounds = params.unwrap(hint)
    if bounds is not None:
        entry = describe_type(hint, default)
        ends = {"min": bounds.min, "max": bounds.max, "min_open": bounds.min_open, "max_open": bounds.max_open}
        entry.update(ends)
        return {k: v for k, v in entry.items() if v is not None and v is not False}
    if dataclasses.is_dataclass(hint):
        return {"type": "object", "fields": describe_fields(hint, default)}
    origin = typing.get_origin(hint)
    if origin is list:
        (inner,) = typing.get_args(hint)
        return {"type": "list", "items": describe_type(inner)}
    if origin is typing.Literal:
        choices = list(typing.get_args(hint))
        kinds = {type(c) for c in choices}
        kind = {str: "str", int: "int", float: "float", bool: "bool"}[kinds.pop()] if len(kinds) == 1 else "any"
        return {"type": kind, "choices": choices}
    for kind, name in ((bool, "bool"), (int, "int"), (float, "float"), (str, "str")):
        if hint is kind:
            return {"type": name}
    return {"type": "any"}


def describe_fields(cls: type, defaults: Any = None) -> dict[str, Any]:
    hints = typing.get_type_hints(cls, include_extras=True)
    defaults = cls() if defaults is None else defaults
    out = {}
    for f in dataclasses.fields(cls):
        entry = describe_type(hints[f.name], getattr(defaults, f.name))
        if entry["type"] != "object":
            entry["default"] = getattr(defaults, f.name)
        out[f.name] = entry
    return out


def export() -> dict[str, Any]:
    return {key: describe_fields(params_class(key)) for key in PARAMS}


def protocol_table() -> dict[str, Any]:
    """`protocol_choices.CHOICES` by job kind and parameter path, so that
    `sweep plan --explain` can say what `protocol` picks for a parameter
    no layer sets."""
    from .protocol_choices import CHOICES

    table: dict[str, Any] = {}
    for choice in CHOICES:
        for kind, path in choice.paths.items():
            table.setdefault(kind, {})[path] = {"paper": choice.paper, "reference": choice.reference}
    return table


def write_into(catalog_path: Path) -> bool:
    """Puts the schema into `catalog.json` under `params`; returns whether
    the file changed."""
    text = catalog_path.read_text()
    catalog = json.loads(text)
    catalog["params"] = export()
    catalog["protocol_choices"] = protocol_table()
    # allow_nan=False: sweep's JSON reader, like JSON, has no NaN.
    new = json.dumps(catalog, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
    if new == text:
        return False
    catalog_path.write_text(new)
    return True
