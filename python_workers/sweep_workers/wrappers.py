"""Gymnasium wrappers: record trajectories, and replace the reward with a
learned one. Both sit inside SB3's Monitor-wrapped env stack, so Monitor
still reports the true return."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch


class TrajectoryRecorder(gym.Wrapper):
    """Keeps every finished episode's (obs, action) steps and its
    undiscounted and discounted true returns."""

    def __init__(self, env: gym.Env, gamma: float = 0.99):
        super().__init__(env)
        self.gamma = gamma
        self.episodes: list[dict] = []
        self._obs: list[np.ndarray] = []
        self._act: list[np.ndarray] = []
        self._rewards: list[float] = []
        self._last_obs = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs, self._act, self._rewards = [], [], []
        self._last_obs = obs
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._obs.append(np.asarray(self._last_obs, dtype=np.float32))
        self._act.append(np.asarray(action, dtype=np.float32))
        self._rewards.append(float(reward))
        self._last_obs = obs
        if terminated or truncated:
            r = np.asarray(self._rewards)
            self.episodes.append(
                {
                    "obs": np.stack(self._obs),
                    "act": np.stack(self._act),
                    "return": float(r.sum()),
                    "discounted_return": float((r * self.gamma ** np.arange(len(r))).sum()),
                }
            )
        return obs, reward, terminated, truncated, info


class LearnedReward(gym.Wrapper):
    """Replaces the reward with r̂(s, a) from `model` (fixed offline; online
    it trains between steps); at episode end `info["learned_return"]` holds
    the episode's undiscounted r̂ sum, and every step's `info["env_reward"]`
    the true reward."""

    def __init__(self, env: gym.Env, model: torch.nn.Module):
        super().__init__(env)
        self.model = model.eval()
        self._last_obs = None
        self._learned = 0.0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._last_obs = obs
        self._learned = 0.0
        return obs, info

    def step(self, action):
        obs, true_reward, terminated, truncated, info = self.env.step(action)
        x = np.concatenate([np.asarray(self._last_obs, dtype=np.float32), np.asarray(action, dtype=np.float32)])
        with torch.no_grad():
            reward = float(self.model(torch.from_numpy(x)))
        self._learned += reward
        self._last_obs = obs
        info["env_reward"] = true_reward
        if terminated or truncated:
            info["learned_return"] = self._learned
        return obs, reward, terminated, truncated, info
