"""The online loop every online method shares (paper, "Online Feedback
Experiments"): SAC acts on the mean of a reward ensemble; on a schedule,
segments of recent episodes go to a simulated teacher, the ensemble trains
on all feedback so far, and every stored transition is relabelled with it.

A method module (`methods/pebble.py`, `surf.py`, `qpa.py`, `r4_online.py`,
`rbrl_online.py`) holds its complete parameters and its `Feedback`: which
segments it asks about, what its teacher answers, and the loss its
ensemble learns with. This module holds what they share, once: the
schedule, the reward ensemble, the episode pool and the TAC reservoir, and
the loop between SAC rounds (`FeedbackLoop`) with PEBBLE's pre-training,
critic reset and QPA's hybrid replay, each switched by the method's own
parameters (`LoopParams`).

Per episode the `episode` event carries the true return, the learned
return (under the model of that moment) and the feedback used so far; each
query, reward update and relabelling is an event too.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Callable, Literal, Protocol

import gymnasium as gym
import numpy as np
import torch

from .envs import make_env
from .offline import tac
from .params import Count, Steps
from .protocol import BadSpec, Events, Job
from .reward_models import SIZES, Ensemble, Scaled, make_reward_model
from .checkpoint import run_sac
from .sac import SacParams
from .sac_backend import EpisodeLog, SacBackend, make_backend, monitored
from .segments import Episode
from .wrappers import LearnedReward


@dataclass
class ScheduleParams:
    """When to ask for feedback and how much."""

    kind: Literal["uniform", "dynamic"] = "uniform"
    """`uniform`: every `interval` steps (the baselines); `dynamic`: after
    the waits in `intervals` (R4), frequent at first and then sparser."""
    first: Steps = 0
    """Env step of the first query; 0: right after the seed and
    unsupervised steps (uniform) or after `intervals[0]` steps (dynamic)."""
    interval: Count = 20_000
    intervals: list[Count] = field(default_factory=lambda: [10_000, 10_000, 20_000, 30_000, 30_000, 30_000, 40_000, 40_000, 40_000, 50_000])
    """Dynamic: the wait after the first query is `intervals[1]`, and so on; the last repeats."""
    per_query: Count = 10
    """Feedback per query: rated segments, or compared pairs."""
    budget: Steps = 100
    """Total feedback; no queries, reward updates or relabelling after it is spent."""


class Schedule:
    def __init__(self, p: ScheduleParams, start: int):
        if p.kind not in ("uniform", "dynamic"):
            raise BadSpec(f"params.schedule.kind: {p.kind!r}; use uniform or dynamic")
        if p.kind == "dynamic" and not p.intervals:
            raise BadSpec("params.schedule.intervals: give at least one wait for the dynamic schedule")
        self.p = p
        self.queries = 0
        if p.first:
            self.next = p.first
        else:
            self.next = p.intervals[0] if p.kind == "dynamic" else start

    def due(self, step: int, feedback: int) -> bool:
        return feedback < self.p.budget and step >= self.next

    def size(self, feedback: int) -> int:
        return min(self.p.per_query, self.p.budget - feedback)

    def advance(self, step: int) -> None:
        self.queries += 1
        if self.p.kind == "uniform":
            self.next = step + self.p.interval
        else:
            self.next = step + self.p.intervals[min(self.queries, len(self.p.intervals) - 1)]


@dataclass
class RewardNetParams:
    architecture: Literal["medium", "large", "bpref"] = "large"
    """`large` (the paper's online model: 1 hidden layer of 100), `bpref` (3 × 256), or `medium`."""
    members: Count = 3
    tanh_output: bool = True
    hidden: list[Count] = field(default_factory=list)
    """Hidden widths in place of the architecture's (its activation kept),
    e.g. a narrower B-Pref network where CPU time is short."""


class LoopParams(Protocol):
    """The fields of a method's parameters the shared loop reads; every
    online method's dataclass declares them itself, with its own defaults.

    - `sac`: SAC's settings (`sac.SacParams`).
    - `unsupervised_steps`: PEBBLE's pre-training: after the seed steps,
      this many steps learn on the state-entropy reward before the first
      query (B-Pref: 9000); `entropy_k`: k of its k-nearest-neighbour
      state entropy.
    - `reset_critic`: after the first reward update, a fresh critic (B-Pref
      does, after pre-training), then `reset_updates` SAC updates.
    - `segment`: steps per queried segment (δ); `pool`: recent episodes
      kept for queries.
    - `schedule`: when to ask and how much (`ScheduleParams`);
      `reward_net`: the ensemble (`RewardNetParams`).
    - `hybrid_fraction`: QPA's hybrid replay: this share of each SAC batch
      comes from the newest `hybrid_episodes` episodes, from the first
      reward update until the budget is spent (QPA `train_QPA.py:229-262`).
    - `normalize_reward`: after each reward update, SAC's reward is r̂
      divided by its standard deviation over the replay buffer.
    - `tac_episodes`: episodes kept (a uniform reservoir over the run) to
      score the final reward model's ranking against the true returns.
    """

    sac: SacParams
    unsupervised_steps: int
    entropy_k: int
    reset_critic: bool
    reset_updates: int
    segment: int
    pool: int
    schedule: ScheduleParams
    reward_net: RewardNetParams
    hybrid_fraction: float
    hybrid_episodes: int
    normalize_reward: bool
    tac_episodes: int


class Feedback(Protocol):
    """What a method adds to the shared loop."""

    def query(self, pool: list[Episode], n: int, recent_returns: list[float]) -> dict:
        """Choose `n` items from `pool` and ask the teacher about them;
        returns at least `asked` (what the budget counts) and `answered`.
        `recent_returns`: the true returns of the last 10 episodes."""

    def train(self) -> dict:
        """Train the ensemble on all feedback so far; returns at least
        `loss` (None when nothing was trained) and `gradient_steps`."""


class OnlineReward(LearnedReward):
    """The learned reward of the ensemble's current mean r̂(s, a), which
    changes as it trains; also keeps each episode's steps and true rewards
    and hands finished episodes over."""

    def __init__(self, env: gym.Env, model: torch.nn.Module, pool: deque, reservoir: "Reservoir"):
        super().__init__(env, model)
        self.pool, self.reservoir = pool, reservoir
        self._steps: list[np.ndarray] = []
        self._true: list[float] = []

    def reset(self, **kwargs):
        self._steps, self._true = [], []
        return super().reset(**kwargs)

    def step(self, action):
        self._steps.append(np.concatenate([np.asarray(self._last_obs, dtype=np.float32), np.asarray(action, dtype=np.float32)]))
        obs, reward, terminated, truncated, info = super().step(action)
        self._true.append(float(info["env_reward"]))
        if terminated or truncated:
            episode = Episode(np.stack(self._steps), np.asarray(self._true, dtype=np.float32))
            self.pool.append(episode)
            self.reservoir.offer(episode)
        return obs, reward, terminated, truncated, info


class Reservoir:
    """A uniform sample of up to `size` of all episodes seen (Algorithm R)."""

    def __init__(self, size: int, rng: np.random.Generator):
        self.size, self.rng = size, rng
        self.items: list[Episode] = []
        self.seen = 0

    def offer(self, episode: Episode) -> None:
        self.seen += 1
        if len(self.items) < self.size:
            self.items.append(episode)
        else:
            j = int(self.rng.integers(0, self.seen))
            if j < self.size:
                self.items[j] = episode


class FeedbackLoop:
    """Runs the schedule between SAC rounds: after a round's transitions
    are stored (`after_round`), so a relabelling covers them. `reward` is
    what the agent is rewarded with: the ensemble's mean times a scale."""

    def __init__(self, events: Events, p: LoopParams, feedback: Feedback, reward: Scaled, pool: deque, sac: SacBackend):
        self.log = EpisodeLog(events, p.sac.total_steps, p.sac.total_episodes)
        self.events, self.p, self.feedback, self.reward, self.pool, self.sac = events, p, feedback, reward, pool, sac
        self.schedule = Schedule(p.schedule, p.sac.learning_starts + p.unsupervised_steps)
        self.used = 0
        self.seconds = {"query": 0.0, "reward_learning": 0.0, "relabel": 0.0}
        self.reward_updates = 0
        self.hybrid, self.newest = 0.0, 0
        if p.unsupervised_steps > 0:
            sac.state_entropy(p.entropy_k)

    def after_step(self, step: int, t) -> bool:
        return self.log.after_step(step, t, feedback=self.used)

    def after_round(self, step: int) -> None:
        sac = self.sac
        if self.pool:
            self.newest = self.p.hybrid_episodes * len(self.pool[-1].rewards)
            sac.hybrid_replay(self.hybrid, self.newest)
        if not (self.pool and self.schedule.due(step, self.used)):
            return
        started = time.monotonic()
        answer = self.feedback.query(list(self.pool), self.schedule.size(self.used), self.log.returns[-10:])
        self.used += answer["asked"]
        self.schedule.advance(step)
        queried = time.monotonic()
        self.events.emit("query", step=step, feedback=self.used, **answer)
        self.events.metric("feedback", self.used, step=step)

        trained = self.feedback.train()
        learned = time.monotonic()
        self.reward_updates += 1
        self.events.emit("reward_update", step=step, update=self.reward_updates, seconds=learned - queried, **trained)
        if trained.get("loss") is not None:
            self.events.metric("reward_loss", trained["loss"], step=step)

        relabelled = sac.relabel(self.reward.model)
        if self.p.normalize_reward:
            self.reward.scale.fill_(sac.rescale_rewards())
        done = time.monotonic()
        scale = float(self.reward.scale)
        self.events.emit("relabel", step=step, transitions=relabelled, scale=scale, seconds=done - learned)
        self.seconds["query"] += queried - started
        self.seconds["reward_learning"] += learned - queried
        self.seconds["relabel"] += done - learned

        if self.reward_updates == 1:
            sac.state_entropy(None)
            if self.p.reset_critic:
                sac.reset_critic()
                sac.update(self.p.reset_updates)
            # QPA's hybrid replay begins after pre-training and the reset
            # updates, which sample uniformly (`train_QPA.py:195-262`).
            self.hybrid = self.p.hybrid_fraction
        if self.used >= self.p.schedule.budget:
            self.hybrid = 0.0  # QPA: hybrid replay only while feedback is collected
        sac.hybrid_replay(self.hybrid, self.newest)


def make_ensemble(in_dim: int, p: RewardNetParams) -> Ensemble:
    """The reward ensemble `reward_net` describes (`reward_models.make_reward_model`)."""
    if p.members < 1:
        raise BadSpec(f"params.reward_net.members: {p.members}; use at least 1")
    if p.architecture not in SIZES:
        raise BadSpec(f"params.reward_net.architecture: {p.architecture!r}; known: {', '.join(SIZES)}")
    return make_reward_model(in_dim, p.architecture, p.members, p.tanh_output, hidden=p.hidden, ensemble=True)


def run(job: Job, events: Events, p: LoopParams, make_feedback: Callable[[list[torch.nn.Module], np.random.Generator], Feedback]) -> dict:
    """Runs an online method: `make_feedback(members, rng)` builds its
    `Feedback` on the reward ensemble's members and the run's query RNG."""

    def build() -> dict:
        rng = np.random.default_rng(job.seed)
        base = monitored(make_env(job.env))
        in_dim = base.observation_space.shape[0] + base.action_space.shape[0]
        ensemble = make_ensemble(in_dim, p.reward_net)
        pool: deque = deque(maxlen=p.pool)
        reservoir = Reservoir(p.tac_episodes, np.random.default_rng([job.seed, 1]))
        reward = Scaled(ensemble, 1.0)
        env = OnlineReward(base, reward, pool, reservoir)
        sac = make_backend(env, p.sac, seed=job.seed, device=job.device, online=True)
        try:
            feedback = make_feedback(list(ensemble.members), rng)
        except ValueError as e:  # a bad selection, teacher or training setting
            raise BadSpec(f"params: {e}") from None
        loop = FeedbackLoop(events, p, feedback, reward, pool, sac)
        return {"sac": sac, "loop": loop, "ensemble": ensemble, "reward": reward, "reservoir": reservoir}

    # Everything the loop changes is in the state, so a checkpoint resumes it.
    state = run_sac(job, events, build, p.sac.total_steps, p.sac.checkpoint_seconds)
    sac, loop, ensemble, reward, seconds = (state[k] for k in ("sac", "loop", "ensemble", "reward", "seconds"))

    kept = state["reservoir"].items
    with torch.no_grad():
        learned = np.array([float(ensemble(torch.from_numpy(e.obs_act)).sum()) for e in kept])
    true = np.array([e.ret for e in kept])
    np.savez_compressed(job.artifacts / "tac_pairs.npz", env_return=true, learned_return=learned)
    torch.save(ensemble.state_dict(), job.artifacts / "reward_model.pt")
    final_tac = tac(true, learned)
    if final_tac is not None:
        events.metric("tac", final_tac)
    last = loop.log.returns[-10:]
    overhead = sum(loop.seconds.values())
    return {
        "tac": final_tac,
        "feedback": loop.used,
        "queries": loop.schedule.queries,
        "reward_updates": loop.reward_updates,
        "episodes": loop.log.episodes,
        "steps": sac.steps,
        "mean_return_last_10": float(np.mean(last)) if last else None,
        "seconds": seconds,
        "seconds_by_part": loop.seconds,
        "feedback_share": overhead / seconds if seconds > 0 else None,
        "steps_per_second": sac.steps / seconds if seconds > 0 else None,
        "reward_scale": float(reward.scale),
        "gradient_updates": sac.gradient_updates,
        "policy_sha256": sac.parameters_sha256(),
        "params": asdict(p),
    }
