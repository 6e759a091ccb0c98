"""Environment construction by catalog name, seeded."""

from __future__ import annotations

import gymnasium as gym

from .catalog import env_spec
from .protocol import BadSpec


def make_env(name: str) -> gym.Env:
    """A fresh environment for `name`; seed it with `reset(seed=...)`."""
    try:
        spec = env_spec(name)
    except KeyError:
        raise BadSpec(f"unknown environment {name!r}") from None
    if spec["suite"] == "gymnasium":
        return gym.make(spec["id"])
    if spec["suite"] == "dm_control":
        from . import dmc

        return dmc.make(spec["id"])
    raise BadSpec(f"environment {name!r}: suite {spec['suite']!r} is not implemented")
