"""The SAC backend interface: `sac_backend.train`, the loop every method
runs, is SB3's own `OffPolicyAlgorithm.learn` step for step — the same
seed gives the same parameters, replay buffer, counters and episodes as
`agent.learn` — with either backend, for several `train_freq` and
`gradient_steps`; an episode limit stops both at the same step; and the
online hooks act through the interface on what the update samples."""

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback

from sweep_workers.envs import make_env
from sweep_workers.replay import OnlineReplayBuffer
from sweep_workers.sac import SacParams, make_sac
from sweep_workers.sac_backend import Transition, parameters_sha256, train, wrap


def params(backend: str, train_freq: int = 1, gradient_steps: int = 1, total: int = 260, learning_starts: int = 60) -> SacParams:
    return SacParams(
        total_steps=total,
        learning_starts=learning_starts,
        batch_size=16,
        buffer_size=1000,
        net_arch=[16, 16],
        train_freq=train_freq,
        gradient_steps=gradient_steps,
        target_update_interval=2,
        backend=backend,
    )


class Episodes(BaseCallback):
    """The step at which each episode ended, from SB3's callback; stops after `limit` episodes if > 0."""

    def __init__(self, limit: int = 0):
        super().__init__()
        self.ends: list[int] = []
        self.limit = limit

    def _on_step(self) -> bool:
        self.ends += [int(self.num_timesteps) for info in self.locals["infos"] if "episode" in info]
        return not self.limit or len(self.ends) < self.limit


def by_learn(p: SacParams, limit: int = 0):
    torch.manual_seed(0)
    agent = make_sac(make_env("inverted_double_pendulum"), p, seed=3, device="cpu", replay_buffer_class=OnlineReplayBuffer)
    episodes = Episodes(limit)
    agent.learn(p.total_steps, callback=episodes)
    return agent, episodes.ends


def by_train(p: SacParams, limit: int = 0):
    torch.manual_seed(0)
    agent = make_sac(make_env("inverted_double_pendulum"), p, seed=3, device="cpu", replay_buffer_class=OnlineReplayBuffer)
    ends: list[int] = []

    def after_step(step: int, t: Transition) -> bool:
        ends.extend(step for info in t.infos if "episode" in info)
        return not limit or len(ends) < limit

    train(wrap(agent), p.total_steps, after_step)
    return agent, ends


def same_run(a, b) -> None:
    assert parameters_sha256(a) == parameters_sha256(b)
    assert (a.num_timesteps, a._n_updates) == (b.num_timesteps, b._n_updates)
    n = a.replay_buffer.size()
    assert n == b.replay_buffer.size() > 0
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        assert np.array_equal(getattr(a.replay_buffer, name)[:n], getattr(b.replay_buffer, name)[:n]), name


@pytest.mark.parametrize("backend", ["sb3", "lean"])
# (8, 1) and (7, -1): neither learning_starts (60) nor total_steps (260) is
# a multiple of train_freq, where counting rounds goes wrong most easily.
@pytest.mark.parametrize("train_freq, gradient_steps", [(1, 1), (4, 1), (3, 2), (2, -1), (8, 1), (7, -1)])
def test_train_is_sb3s_learn(backend, train_freq, gradient_steps):
    p = params(backend, train_freq, gradient_steps)
    (learned, learned_ends), (trained, trained_ends) = by_learn(p), by_train(p)
    same_run(learned, trained)
    assert learned_ends == trained_ends and len(trained_ends) >= 2  # InvertedDoublePendulum falls often early on
    # SB3's own count (learn, above) is what SacParams predicts.
    assert learned._n_updates == p.gradient_updates()


@pytest.mark.parametrize("backend", ["sb3", "lean"])
def test_an_episode_limit_stops_both_loops_at_the_same_step(backend):
    p = params(backend, total=2000)
    (learned, learned_ends), (trained, trained_ends) = by_learn(p, limit=3), by_train(p, limit=3)
    same_run(learned, trained)
    assert learned_ends == trained_ends and len(trained_ends) == 3
    assert trained.num_timesteps == trained_ends[-1] < 2000


def test_the_hooks_reach_what_the_update_samples():
    env = make_env("inverted_double_pendulum")
    sac = wrap(make_sac(env, params("sb3"), seed=0, device="cpu", replay_buffer_class=OnlineReplayBuffer))
    train(sac, 80, lambda step, t: True)  # 80 stored transitions, 20 updates
    assert (sac.steps, sac.gradient_updates) == (80, 20)
    obs_dim = env.observation_space.shape[0]

    sac.relabel(lambda x: x[:, obs_dim])  # r = the stored action's first component
    batch = sac.buffer.sample(16)
    assert torch.equal(batch.rewards[:, 0], batch.actions[:, 0].float())

    sac.state_entropy(1)
    states = torch.from_numpy(sac.buffer.observations[:80, 0])
    batch = sac.buffer.sample(80)
    # The running std is fitted on this batch alone, so the reward is the
    # nearest-neighbour distance divided by that batch's std.
    distance = torch.cdist(batch.observations, states).kthvalue(2, dim=1).values
    assert torch.allclose(batch.rewards[:, 0], distance / distance.std(unbiased=False))
    sac.state_entropy(None)
    assert sac.buffer.intrinsic is None

    sac.hybrid_replay(1.0, 5)
    newest = {tuple(o) for o in sac.buffer.observations[75:80, 0].tolist()}
    assert {tuple(o) for o in sac.buffer.sample(64).observations.tolist()} <= newest

    before = sac.parameters_sha256()
    sac.reset_critic()
    assert sac.parameters_sha256() != before
    sac.update(3)
    assert sac.gradient_updates == 23


def test_methods_reach_sac_only_through_the_backend():
    """No method, pipeline or stage module imports Stable-Baselines3 or
    touches an agent's internals; `sac_backend.py` is where that happens."""
    import ast
    from pathlib import Path

    root = Path(__file__).parent.parent / "sweep_workers"
    modules = [*sorted((root / "methods").glob("*.py")), *sorted((root / "stages").glob("*.py"))]
    modules += [root / name for name in ("online.py", "offline.py", "feedback.py", "learners.py")]
    internals = {"agent", "replay_buffer", "num_timesteps", "_n_updates", "policy", "critic", "learn", "train_freq"}
    for path in modules:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith("stable_baselines3"), f"{path.name} imports {node.module}"
            if isinstance(node, ast.Import):
                assert not any(a.name.startswith("stable_baselines3") for a in node.names), path.name
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "sac":
                assert node.attr not in internals, f"{path.name}:{node.lineno} uses sac.{node.attr}"
