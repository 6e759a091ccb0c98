"""What a method's loop calls on Soft Actor-Critic, and the loop itself.

`SacBackend` is the whole of SAC as the methods see it: act, step the
environment, store the transition, update, and the replay-buffer hooks of
online reward learning (relabelling, the state-entropy reward, critic
reset, hybrid replay). Both backends implement it — `Sb3Backend` over
Stable-Baselines3's SAC (`sac.py`) and `LeanBackend` over the lean SAC
(`sac_lean.py`) — so no method module touches SB3 internals; this module
is the one place that does.

Both agents are SB3 `OffPolicyAlgorithm`s, so the stepping (`begin`,
`act`, `step`, `store`) is SB3's own code, called in the order of SB3's
`OffPolicyAlgorithm.learn`/`collect_rollouts` (stable_baselines3 2.9.2,
the locked version: `begin` calls the private `_setup_learn` with
positional arguments, so another SB3 version needs this checked again).
A run made of `train` here has the numbers of the run `agent.learn(...)`
with callbacks made — parameters, replay buffer, update counts, episode
ends (`tests/test_sac_backend.py`, `tests/test_golden_episodes.py`) —
but not its logging bookkeeping, which changes no number: SB3's
`ep_info_buffer` stays empty and `_episode_num` 0, and nothing is dumped
to SB3's logger (episodes are logged by `EpisodeLog`). Only critic reset
and the parameter hash differ between the backends; an update is each
agent's own `train`.

Checkpoints: a backend pickles with its agent, environment and replay
buffer (`checkpoint.py`); after `torch.load`, `begin` continues the run
where it stopped.
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.monitor import Monitor

from .protocol import Events
from .replay import CompactReplayBuffer, OnlineReplayBuffer, StateEntropy
from .sac import SacParams, make_sac
from .sac_lean import LeanSAC


@dataclass
class Transition:
    """One environment step as SB3's vectorised env returns it (one env):
    the action taken, its [-1, 1] form the buffer stores, the next
    observation (the next episode's first when `dones[0]`), the reward
    the env wrapper stack gave, and the step's infos (Monitor's `episode`
    at an episode's end)."""

    action: np.ndarray
    buffer_action: np.ndarray
    new_obs: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    infos: list[dict]


class SacBackend(ABC):
    """The operations a method's loop calls on SAC. Each keeps SB3's
    meaning, so the two backends are interchangeable."""

    def __init__(self, agent):
        self.agent = agent

    # --- settings and counters ---------------------------------------------

    @property
    def steps(self) -> int:
        """Environment steps taken over the run (SB3's `num_timesteps`)."""
        return int(self.agent.num_timesteps)

    @property
    def gradient_updates(self) -> int:
        """Gradient updates over the run, the extra ones after a critic reset included."""
        return int(self.agent._n_updates)

    @property
    def train_freq(self) -> int:
        """Environment steps per round; an update follows each round."""
        return int(self.agent.train_freq.frequency)

    @property
    def gradient_steps(self) -> int:
        """Gradient updates after each round."""
        return int(self.agent.gradient_steps)

    @property
    def learning_starts(self) -> int:
        """Steps of uniform random actions, and no updates, before learning."""
        return int(self.agent.learning_starts)

    @property
    def buffer(self) -> OnlineReplayBuffer:
        return self.agent.replay_buffer

    # --- the loop -------------------------------------------------------------

    def begin(self, total_steps: int) -> None:
        """Prepare to run up to `total_steps` env steps in all: reset the
        env on a fresh run, keep its state on a resumed one (SB3's
        `_setup_learn`, as `learn` calls it)."""
        fresh = self.steps == 0
        self.agent._setup_learn(max(0, total_steps - self.steps), None, fresh, "run", False)

    def act(self) -> tuple[np.ndarray, np.ndarray]:
        """The action for the current observation and its [-1, 1] form for
        the buffer: uniform random before `learning_starts`, else a sample
        of the policy (SB3 `_sample_action`, no action noise)."""
        return self.agent._sample_action(self.agent.learning_starts, None, 1)

    def step(self, action: np.ndarray, buffer_action: np.ndarray) -> Transition:
        """One environment step; a finished episode resets the env (SB3's VecEnv)."""
        new_obs, rewards, dones, infos = self.agent.env.step(action)
        self.agent.num_timesteps += 1
        return Transition(action, buffer_action, new_obs, rewards, dones, infos)

    def store(self, t: Transition) -> None:
        """Put the transition into the replay buffer (the terminal
        observation as next state at an episode's end) and advance the
        current observation (SB3 `_store_transition`)."""
        a = self.agent
        a._store_transition(a.replay_buffer, t.buffer_action, t.new_obs, t.rewards, t.dones, t.infos)
        a._update_current_progress_remaining(a.num_timesteps, a._total_timesteps)

    def update(self, gradient_steps: int) -> None:
        """`gradient_steps` SAC updates (critics, actor, temperature, and
        the target critics where `target_update_interval` says), each on a
        fresh batch of `batch_size` from the replay buffer: the agent's own
        `train`, SB3's or the lean one."""
        self.agent.train(gradient_steps=gradient_steps, batch_size=self.agent.batch_size)

    # --- hooks of online reward learning ----------------------------------------

    def relabel(self, reward_fn: Callable[[torch.Tensor], torch.Tensor]) -> int:
        """Every stored transition's reward becomes `reward_fn([s, a])`;
        returns how many were rewritten (`OnlineReplayBuffer.relabel`)."""
        return self.buffer.relabel(reward_fn)

    def rescale_rewards(self) -> float:
        """Divide every stored reward by their standard deviation; returns the factor."""
        return self.buffer.rescale_to_unit_sd()

    def state_entropy(self, k: int | None) -> None:
        """From now on, sampled batches carry the k-nearest-neighbour
        state-entropy reward instead of the stored one (PEBBLE's
        unsupervised pre-training); `None` returns to the stored reward."""
        self.buffer.intrinsic = StateEntropy(k) if k is not None else None

    def hybrid_replay(self, fraction: float, newest: int) -> None:
        """From now on, `fraction` of each batch comes from the `newest`
        stored transitions (QPA's hybrid experience replay); 0: uniform."""
        self.buffer.recent_fraction = fraction
        self.buffer.recent_size = newest

    @abstractmethod
    def reset_critic(self) -> None:
        """Fresh critic weights, target critics a copy of them, fresh
        critic optimizer state (PEBBLE, after pre-training); actor and
        temperature stay as they are."""

    @abstractmethod
    def parameters_sha256(self) -> str:
        """SHA-256 over actor, critics and target critics (and, lean, log α),
        to compare runs bit for bit."""


class Sb3Backend(SacBackend):
    """Stable-Baselines3's SAC (`sac._SAC`), the reference backend."""

    def reset_critic(self) -> None:
        agent = self.agent
        for module in agent.critic.modules():
            if isinstance(module, torch.nn.Linear):
                module.reset_parameters()
        agent.critic_target.load_state_dict(agent.critic.state_dict())
        optimizer = agent.critic.optimizer
        agent.critic.optimizer = type(optimizer)(agent.critic.parameters(), **optimizer.defaults)

    def parameters_sha256(self) -> str:
        h = hashlib.sha256()
        for name, tensor in sorted(self.agent.policy.state_dict().items()):
            h.update(name.encode() + b"\0" + tensor.detach().cpu().numpy().tobytes())
        return h.hexdigest()


class LeanBackend(SacBackend):
    """The lean SAC of `sac_lean.py` (`sac.backend: lean`)."""

    def reset_critic(self) -> None:
        self.agent.reset_critic()

    def parameters_sha256(self) -> str:
        return self.agent.parameters_sha256()


def monitored(env: gym.Env) -> gym.Env:
    """`env` under SB3's Monitor, which puts each finished episode's return
    and length into the step's info (what `EpisodeLog` reports). It goes
    right on the environment, below any wrapper that replaces the reward,
    so the return it reports is the true one."""
    return Monitor(env)


def wrap(agent) -> SacBackend:
    """The backend of an agent `sac.make_sac` built."""
    return LeanBackend(agent) if isinstance(agent, LeanSAC) else Sb3Backend(agent)


def parameters_sha256(agent) -> str:
    """The parameter hash of an agent `sac.make_sac` built."""
    return wrap(agent).parameters_sha256()


def make_backend(env: gym.Env, params: SacParams, seed: int, device: str, online: bool = False) -> SacBackend:
    """SAC on `env` with `params` (`sac.make_sac`); `online`: with the replay
    buffer online reward learning rewrites. Either buffer checkpoints
    without its unused capacity (`replay.CompactReplayBuffer`)."""
    buffer = OnlineReplayBuffer if online else CompactReplayBuffer
    return wrap(make_sac(env, params, seed=seed, device=device, replay_buffer_class=buffer))


def train(
    sac: SacBackend,
    total_steps: int,
    after_step: Callable[[int, Transition], bool],
    after_round: Callable[[int], None] | None = None,
    before_round: Callable[[bool], None] | None = None,
) -> None:
    """SAC's loop (SB3 `OffPolicyAlgorithm.learn` with one env): rounds of
    `train_freq` steps, each step acted, taken and stored, then
    `gradient_steps` updates once past `learning_starts`, until
    `total_steps` env steps in all.

    `after_step(step, transition)` sees each step before it is stored
    (SB3's `callback.on_step`); False ends the run there. `after_round(step)`
    runs after a round's transitions are stored and before its update
    (`on_rollout_end`: where online methods ask for feedback and relabel,
    so a relabelling covers the last step). `before_round(first)` runs at
    each round's start (`on_rollout_start`: where checkpoints are taken),
    `first` for the first round of this call."""
    sac.begin(total_steps)
    first = True
    while sac.steps < total_steps:
        if before_round is not None:
            before_round(first)
        first = False
        for _ in range(sac.train_freq):
            t = sac.step(*sac.act())
            if not after_step(sac.steps, t):
                return
            sac.store(t)
        if after_round is not None:
            after_round(sac.steps)
        # SB3: a negative `gradient_steps` means one update per step taken.
        updates = sac.gradient_steps if sac.gradient_steps >= 0 else sac.train_freq
        if sac.steps > sac.learning_starts and updates > 0:
            sac.update(updates)


class EpisodeLog:
    """Emits an `episode` event per finished episode and `progress`
    events; ends the run after `total_episodes` episodes if that is set.
    Its `after_step` is `train`'s."""

    def __init__(self, events: Events, total_steps: int, total_episodes: int = 0):
        self.events = events
        self.total_steps = total_steps
        self.total_episodes = total_episodes
        self.episodes = 0
        self.returns: list[float] = []
        self.learned_returns: list[float] = []

    def after_step(self, step: int, t: Transition, **fields) -> bool:
        """`fields`: extra fields of an `episode` event (online: the feedback used)."""
        for info in t.infos:
            episode = info.get("episode")
            if episode is not None:
                self.episodes += 1
                ret = float(episode["r"])
                self.returns.append(ret)
                learned = {}
                if "learned_return" in info:
                    self.learned_returns.append(float(info["learned_return"]))
                    learned = {"learned_return": info["learned_return"]}
                self.events.emit(
                    "episode", step=step, episode=self.episodes, env_return=ret, length=int(episode["l"]), **learned, **fields
                )
        if self.total_episodes:
            self.events.progress(self.episodes, self.total_episodes)
            return self.episodes < self.total_episodes
        self.events.progress(step, self.total_steps)
        return True
