"""Environment construction by catalog name, seeded."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from .catalog import env_spec
from .protocol import BadSpec


def make_env(name: str) -> gym.Env:
    """A fresh environment for `name`; seed it with `reset(seed=...)`."""
    try:
        spec = env_spec(name)
    except KeyError:
        raise BadSpec(f"unknown environment {name!r}") from None
    if spec["suite"] == "gymnasium":
        return ResumableMujoco(gym.make(spec["id"]))
    if spec["suite"] == "dm_control":
        from . import dmc

        return dmc.make(spec["id"])
    raise BadSpec(f"environment {name!r}: suite {spec['suite']!r} is not implemented")


class ResumableMujoco(gym.Wrapper):
    """Pickles with the simulation's state. Gymnasium's MuJoCo environments
    pickle as their constructor arguments (EzPickle), so a checkpointed one
    came back freshly built: at time 0 and unseeded. This one keeps
    MuJoCo's integration state (time, qpos, qvel, warm start, controls)
    and the environment's RNG, so a resumed run steps on bit for bit."""

    def __getstate__(self) -> dict:
        import mujoco

        state = self.__dict__.copy()
        u = self.env.unwrapped
        kind = mujoco.mjtState.mjSTATE_INTEGRATION
        sim = np.empty(mujoco.mj_stateSize(u.model, kind))
        mujoco.mj_getState(u.model, u.data, sim, kind)
        state["_simulation"] = (sim, u._np_random)
        return state

    def __setstate__(self, state: dict) -> None:
        import mujoco

        sim, rng = state.pop("_simulation")
        self.__dict__.update(state)
        u = self.env.unwrapped
        mujoco.mj_setState(u.model, u.data, sim, mujoco.mjtState.mjSTATE_INTEGRATION)
        u._np_random = rng
