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
