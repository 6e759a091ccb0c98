"""SB3's replay buffer as checkpoints need it (pickled without its unused
capacity), and with what online reward learning needs of it: relabelling
every stored transition with a new reward model, a state-entropy reward in
place of the stored one (PEBBLE's unsupervised pre-training), and hybrid
sampling that draws part of each batch from the newest transitions (QPA's
hybrid experience replay).

SAC is handed this class through `replay_buffer_class`, so its own update
code stays untouched: the buffer decides what a sampled batch holds.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples


class StateEntropy:
    """The particle-based state-entropy reward of PEBBLE (after APT/RE3):
    each sampled state's distance to its k-th nearest neighbour among all
    stored states, divided by a running standard deviation of that
    distance so its scale stays fixed while the buffer grows."""

    def __init__(self, k: int = 5, chunk: int = 10_000):
        self.k = k
        self.chunk = chunk
        self.count = 0
        self.mean = 0.0
        self.m2 = 0.0

    def distances(self, states: torch.Tensor, stored: torch.Tensor) -> torch.Tensor:
        """k-th nearest-neighbour distance of each of `states` within
        `stored`; the (k+1)-th smallest, since a sampled state is stored
        too and its distance to itself, 0, comes first."""
        parts = [torch.cdist(states, stored[i : i + self.chunk]) for i in range(0, len(stored), self.chunk)]
        dist = torch.cat(parts, dim=1)
        k = min(self.k + 1, dist.shape[1])
        return dist.kthvalue(k, dim=1).values

    def reward(self, states: torch.Tensor, stored: torch.Tensor) -> torch.Tensor:
        d = self.distances(states, stored)
        self._update(d)
        std = np.sqrt(self.m2 / self.count) if self.count > 1 else 1.0
        return d / max(std, 1e-8)

    def _update(self, x: torch.Tensor) -> None:
        """Chan et al.'s parallel update of count, mean and M2 (the reference
        code's mean update is wrong; only its variance is used, as here)."""
        n = len(x)
        if n == 0:
            return
        mean = float(x.mean())
        m2 = float(((x - mean) ** 2).sum())
        delta = mean - self.mean
        total = self.count + n
        self.mean += delta * n / total
        self.m2 += m2 + delta**2 * self.count * n / total
        self.count = total


class CompactReplayBuffer(ReplayBuffer):
    """SB3's `ReplayBuffer`, pickled (for checkpoints) without the part of
    its capacity no transition has reached yet.

    SB3 allocates every array at full capacity up front (1e6 transitions by
    default, zeros), so the buffer of an InvertedDoublePendulum run pickled
    to 160 MB at any step (0.05 MB trimmed, at step 200); under load such a
    checkpoint outlasted sweep's 10 s grace period and the stop lost it. Unpickling pads the
    arrays back with zeros, so the restored buffer equals the saved one
    element for element. One row past `pos` is kept: with
    `optimize_memory_usage` SB3 stores a transition's next observation there.
    """

    _ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        if not self.full:
            used = min(self.pos + 1, self.buffer_size)
            for name in self._ARRAYS:
                if isinstance(state.get(name), np.ndarray):
                    # A view pickles only its own elements.
                    state[name] = state[name][:used]
            state["_trimmed"] = True
        return state

    def __setstate__(self, state: dict) -> None:
        trimmed = state.pop("_trimmed", False)
        self.__dict__.update(state)
        if trimmed:
            for name in self._ARRAYS:
                kept = getattr(self, name, None)
                if isinstance(kept, np.ndarray):
                    whole = np.zeros((self.buffer_size, *kept.shape[1:]), dtype=kept.dtype)
                    whole[: len(kept)] = kept
                    setattr(self, name, whole)


class OnlineReplayBuffer(CompactReplayBuffer):
    """A single-env replay buffer that reward-learning methods can rewrite."""

    intrinsic: StateEntropy | None = None
    """When set, sampled batches carry the state-entropy reward instead of
    the stored reward."""
    recent_fraction: float = 0.0
    """Share of each batch drawn from the newest `recent_size` transitions."""
    recent_size: int = 0

    def stored_obs_act(self, start: int, stop: int) -> torch.Tensor:
        obs = self.observations[start:stop, 0]
        act = self.actions[start:stop, 0]
        return torch.from_numpy(np.concatenate([obs, act], axis=1).astype(np.float32))

    def relabel(self, reward_fn: Callable[[torch.Tensor], torch.Tensor], chunk: int = 4096) -> int:
        """Every stored transition's reward becomes `reward_fn([s, a])`;
        returns how many were rewritten."""
        n = self.size()
        with torch.no_grad():
            for start in range(0, n, chunk):
                stop = min(start + chunk, n)
                self.rewards[start:stop, 0] = reward_fn(self.stored_obs_act(start, stop)).numpy()
        return n

    def rescale_to_unit_sd(self) -> float:
        """Divides every stored reward by their standard deviation; returns
        the factor applied (1 when the rewards are all equal)."""
        n = self.size()
        spread = float(self.rewards[:n, 0].std()) if n > 1 else 0.0
        factor = 1.0 / spread if spread > 0 else 1.0
        self.rewards[:n, 0] *= factor
        return factor

    def sample(self, batch_size: int, env=None) -> ReplayBufferSamples:
        n = self.size()
        recent = min(self.recent_size, n)
        n_recent = int(round(batch_size * self.recent_fraction)) if recent else 0
        inds = np.random.randint(0, n, size=batch_size - n_recent)
        if n_recent:
            # The newest `recent` transitions end just before `pos`, wrapping.
            newest = (self.pos - 1 - np.random.randint(0, recent, size=n_recent)) % self.buffer_size
            inds = np.concatenate([inds, newest])
        batch = self._get_samples(inds, env=env)
        if self.intrinsic is not None:
            stored = torch.from_numpy(self.observations[:n, 0])
            batch = batch._replace(rewards=self.intrinsic.reward(batch.observations, stored).reshape(-1, 1))
        return batch
