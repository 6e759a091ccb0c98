"""The DeepMind Control tasks as gymnasium envs: flat observations, the
task's action bounds, 1000-step episodes ending truncated, and seeding."""

import os
import subprocess
import sys

import numpy as np
import pytest

from sweep_workers.envs import make_env

TASKS = ["walker_walk", "walker_stand", "cheetah_run", "quadruped_walk", "quadruped_run", "humanoid_stand"]


@pytest.mark.parametrize("name", TASKS)
def test_spaces_and_a_step(name):
    env = make_env(name)
    obs, _ = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert obs.shape == env.observation_space.shape
    assert 0.0 <= reward <= 1.0 and not terminated and not truncated


def test_an_episode_is_1000_steps_and_ends_truncated():
    env = make_env("cheetah_run")
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    for t in range(1, 1001):
        _, _, terminated, truncated, _ = env.step(zero)
        assert not terminated
        if truncated:
            break
    assert t == 1000 and truncated


def test_the_same_seed_gives_the_same_episode():
    def rollout(seed):
        env = make_env("walker_walk")
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(20):
            out.append(env.step(rng.uniform(-1, 1, env.action_space.shape))[0])
        return np.stack(out)

    assert np.array_equal(rollout(5), rollout(5))
    assert not np.array_equal(rollout(5), rollout(6))


@pytest.mark.parametrize("gl", ["egl", "osmesa"])
def test_a_users_renderer_setting_does_not_reach_the_workers(gl):
    # With MUJOCO_GL=egl this process died of SIGSEGV once torch loaded
    # triton (Adam imports it); with osmesa, dm_control failed to import.
    code = (
        "from sweep_workers.envs import make_env; import torch; "
        "env = make_env('walker_walk'); env.reset(seed=0); env.step(env.action_space.sample()); "
        "torch.optim.Adam(torch.nn.Linear(2, 2).parameters()); print('stepped')"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env={**os.environ, "MUJOCO_GL": gl}, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0 and out.stdout.strip() == "stepped", out.stderr[-2000:]
