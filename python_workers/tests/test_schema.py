"""The parameter schema sweep checks experiment files against is the one
the workers parse with."""

import inspect
import json
from pathlib import Path

from sweep_workers import catalog as catalog_module
from sweep_workers import schema


def test_catalog_json_holds_the_current_schema():
    on_disk = json.loads((Path(catalog_module.__file__).parent / "catalog.json").read_text())
    assert on_disk["params"] == json.loads(json.dumps(schema.export())), (
        "catalog.json's params are out of date: run `python -m sweep_workers schema`"
    )
    assert on_disk["protocol_choices"] == json.loads(json.dumps(schema.protocol_table())), (
        "catalog.json's protocol table is out of date: run `python -m sweep_workers schema`"
    )


def test_every_job_kind_has_the_class_its_run_parses():
    kinds = {"collect"} | {f"train/{m}" for m in catalog_module.method_names()}
    assert set(schema.PARAMS) == kinds
    for key, target in schema.PARAMS.items():
        module = "stages.collect" if key == "collect" else f"methods.{key.split('/')[1]}"
        source = inspect.getsource(__import__(f"sweep_workers.{module}", fromlist=["run"]).run)
        name = target.split(":")[1]
        assert f"parse({name}," in source, f"{module}.run does not parse {name}"


def test_types_nesting_literals_and_method_defaults_are_described():
    from typing import Annotated, Literal
    from dataclasses import dataclass, field

    from sweep_workers.params import Count, Fraction, Positive, Range

    @dataclass
    class Inner:
        epochs: float = 10.0
        how: Literal["a", "b"] = "a"

    @dataclass
    class Outer:
        steps: Count = 5
        arch: list[Annotated[int, Range(min=1)]] = field(default_factory=lambda: [4, 4])
        lr: Positive = 0.1
        share: Fraction = 0.5
        inner: Inner = field(default_factory=lambda: Inner(epochs=3.0))
        on: bool = True

    assert schema.describe_fields(Outer) == {
        "steps": {"type": "int", "min": 1, "default": 5},
        "arch": {"type": "list", "items": {"type": "int", "min": 1}, "default": [4, 4]},
        "lr": {"type": "float", "min": 0, "min_open": True, "default": 0.1},
        "share": {"type": "float", "min": 0, "max": 1, "default": 0.5},
        "inner": {
            "type": "object",
            "fields": {
                # The outer class's default for the nested field, not Inner's.
                "epochs": {"type": "float", "default": 3.0},
                "how": {"type": "str", "choices": ["a", "b"], "default": "a"},
            },
        },
        "on": {"type": "bool", "default": True},
    }


def test_the_literal_choices_are_the_ones_the_code_dispatches_on():
    import typing

    from sweep_workers import feedback, offline, online, reward_models
    from sweep_workers.methods import pebble

    def choices(cls, name):
        return list(typing.get_args(typing.get_type_hints(cls)[name]))

    assert set(choices(offline.RewardParams, "model")) == set(reward_models.SIZES)
    assert set(choices(online.RewardNetParams, "architecture")) == set(reward_models.SIZES)
    assert set(choices(pebble.PebbleParams, "selection")) == set(feedback.PAIR_SELECTIONS)
    assert set(choices(feedback.SegmentSelection, "how")) == set(feedback.SEGMENT_SELECTIONS)
    assert set(choices(feedback.SegmentSelection, "first")) == {""} | set(feedback.SEGMENT_SELECTIONS)
