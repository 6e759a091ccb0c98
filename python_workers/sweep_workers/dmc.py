"""DeepMind Control Suite tasks as gymnasium environments: observations
flattened into one float32 vector (in the order dm_control lists them),
actions in [-1, 1] mapped linearly onto the task's bounds (quadruped's are
not symmetric; the online reference code normalises them the same way),
seeded through `reset(seed=...)`, and the
suite's own time limit (1000 control steps for the paper's tasks) ending
an episode as truncated, never terminated: these tasks have no terminal
states, so a learner must keep bootstrapping through the last step."""

from __future__ import annotations

import os

# Workers never render, so no renderer is loaded whatever the user's
# environment says: with `MUJOCO_GL=egl` (often set on clusters for
# rendering) dm_control and torch in one process die of SIGSEGV once torch
# loads triton (Adam's construction imports it; tests/test_dmc.py),
# `osmesa` fails to import where OSMesa is missing, and unset, importing
# dm_control probes for a display and warns on every headless run.
os.environ["MUJOCO_GL"] = "disable"

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402
from gymnasium import spaces  # noqa: E402


def _flat_size(spec: dict) -> int:
    return int(sum(np.prod(s.shape, dtype=int) for s in spec.values()))


class DmcEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, domain: str, task: str):
        self.domain, self.task = domain, task
        self._env = suite.load(domain, task, task_kwargs={"random": 0})
        spec = self._env.action_spec()
        self._low, self._high = spec.minimum.astype(np.float64), spec.maximum.astype(np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=spec.shape, dtype=np.float32)
        size = _flat_size(self._env.observation_spec())
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float32)

    @staticmethod
    def _flatten(observation: dict) -> np.ndarray:
        return np.concatenate([np.asarray(v, dtype=np.float32).ravel() for v in observation.values()])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            # The task draws its initial state from this generator; a new
            # one per seed makes reset(seed=s) reproducible.
            self._env = suite.load(self.domain, self.task, task_kwargs={"random": np.random.RandomState(seed)})
        step = self._env.reset()
        return self._flatten(step.observation), {}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        step = self._env.step(self._low + (a + 1.0) * 0.5 * (self._high - self._low))
        truncated = step.last()
        return self._flatten(step.observation), float(step.reward or 0.0), False, truncated, {}


def make(task_id: str) -> DmcEnv:
    """`walker-walk` → DmcEnv("walker", "walk")."""
    domain, task = task_id.split("-", 1)
    return DmcEnv(domain, task)
