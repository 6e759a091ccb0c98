"""Typed params: unknown keys and wrong types are bad specs."""

import pytest

from sweep_workers.params import parse
from sweep_workers.protocol import BadSpec
from sweep_workers.sac import SacParams


def test_defaults_and_coercion():
    p = parse(SacParams, {"total_steps": 600, "learning_rate": 1})
    assert p.total_steps == 600 and p.learning_rate == 1.0 and p.net_arch == [256, 256]
    assert p.gradient_updates() == 0  # learning_starts 1000 > 600


def test_gradient_updates_counts_rounds():
    p = parse(SacParams, {"total_steps": 600, "learning_starts": 300, "gradient_steps": 2, "train_freq": 2})
    assert p.gradient_updates() == 300
    # Rounds end at steps 4, 8, 12 (the last past total_steps): all three
    # past learning_starts, so three updates (by hand from SB3's loop).
    p = parse(SacParams, {"total_steps": 10, "learning_starts": 3, "train_freq": 4})
    assert p.gradient_updates() == 3
    p = parse(SacParams, {"total_steps": 10, "learning_starts": 3, "train_freq": 4, "gradient_steps": -1})
    assert p.gradient_updates() == 12


def test_unknown_key_names_the_known_ones():
    with pytest.raises(BadSpec, match="unknown params: total_step; known: .*total_steps"):
        parse(SacParams, {"total_step": 5})


@pytest.mark.parametrize("value", ["5", 5.5, True, None])
def test_wrong_types(value):
    with pytest.raises(BadSpec, match="params.total_steps: expected an integer"):
        parse(SacParams, {"total_steps": value})


def test_list_items_are_checked():
    with pytest.raises(BadSpec, match=r"params.net_arch\[1\]"):
        parse(SacParams, {"net_arch": [64, "x"]})


def test_a_nested_mapping_applies_over_the_fields_own_default():
    from sweep_workers.methods.surf import SurfParams

    p = parse(SurfParams, {"train": {"batch": 64}, "teacher": {"eps_mistake": 0.1}})
    # SURF's own training defaults survive a file that sets only the batch.
    assert (p.train.batch, p.train.epochs, p.train.counting) == (64, 1000, "samples")
    assert p.teacher.eps_mistake == 0.1 and p.teacher.beta == -1.0
    with pytest.raises(BadSpec, match=r"unknown params.train: batches"):
        parse(SurfParams, {"train": {"batches": 64}})


def test_online_methods_reject_a_bad_nested_type():
    from sweep_workers.methods.r4_online import R4OnlineParams

    with pytest.raises(BadSpec, match=r"params.schedule.intervals\[0\]: expected an integer"):
        parse(R4OnlineParams, {"schedule": {"intervals": ["10k"]}})


def test_a_literal_field_takes_only_its_choices():
    from dataclasses import dataclass
    from typing import Literal

    import pytest

    from sweep_workers.params import parse
    from sweep_workers.protocol import BadSpec

    @dataclass
    class P:
        kind: Literal["uniform", "dynamic"] = "uniform"

    assert parse(P, {"kind": "dynamic"}).kind == "dynamic"
    with pytest.raises(BadSpec, match=r"params.kind: 'dynamc'; use uniform, dynamic"):
        parse(P, {"kind": "dynamc"})


@pytest.mark.parametrize(
    "params, message",
    [
        ({"batch_size": 0}, "params.batch_size: 0; must be at least 1"),
        ({"learning_rate": 0}, r"params.learning_rate: 0.0; must be > 0"),
        ({"gamma": 1.5}, "params.gamma: 1.5; must be between 0 and 1"),
        ({"gradient_steps": -2}, "params.gradient_steps: -2; must be at least -1"),
        ({"net_arch": [64, 0]}, r"params.net_arch\[1\]: 0; must be at least 1"),
    ],
)
def test_a_number_outside_its_range_is_a_bad_spec(params, message):
    with pytest.raises(BadSpec, match=message):
        parse(SacParams, params)


def test_the_ends_of_a_range_are_in_it():
    # SB3's gradient_steps -1 (a round's steps), a discount of 0 and of 1,
    # no warm-up and a linear network are all settings SB3 takes.
    p = parse(SacParams, {"gradient_steps": -1, "gamma": 1, "tau": 0, "learning_starts": 0, "net_arch": []})
    assert (p.gradient_steps, p.gamma, p.tau, p.learning_starts, p.net_arch) == (-1, 1.0, 0.0, 0, [])


def test_an_open_end_is_left_out_and_said_so():
    from sweep_workers.offline import RaterParams

    # raters.balanced_sample needs 0 < imbalance < 1; 0 switches it off.
    assert parse(RaterParams, {"imbalance": 0}).imbalance == 0.0
    with pytest.raises(BadSpec, match=r"params.imbalance: 1.0; must be at least 0 and < 1"):
        parse(RaterParams, {"imbalance": 1})
