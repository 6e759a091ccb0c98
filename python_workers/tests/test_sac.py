"""The shared SAC: target critics move every `target_update_interval`
gradient updates of the run, in SB3's own loop (one update per step),
with either backend."""

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback

from sweep_workers.envs import make_env
from sweep_workers.protocol import BadSpec
from sweep_workers.sac import SacParams, make_sac
from sweep_workers.sac_lean import LeanSAC

BACKENDS = pytest.mark.parametrize("backend", ["sb3", "lean"])


def target_state(agent) -> np.ndarray:
    if isinstance(agent, LeanSAC):
        return agent.nets.target.flat.numpy().copy()
    return torch.cat([p.detach().flatten() for p in agent.critic_target.parameters()]).numpy().copy()


class TargetMoves(BaseCallback):
    """Between env steps (so between SB3's one-update `train` calls):
    how often the target critics changed, and after how many updates."""

    def __init__(self):
        super().__init__()
        self.last = None
        self.moves: list[int] = []

    def _on_step(self) -> bool:
        now = target_state(self.model)
        if self.last is not None and not np.array_equal(now, self.last):
            self.moves.append(int(self.model._n_updates))
        self.last = now
        return True


def learn(interval: int, counting: str = "run", updates: int = 20, backend: str = "sb3"):
    torch.manual_seed(0)
    p = SacParams(
        total_steps=30 + updates,
        learning_starts=30,
        batch_size=8,
        buffer_size=200,
        net_arch=[8, 8],
        target_update_interval=interval,
        backend=backend,
        **({} if counting == "run" else {"target_update_counting": counting}),
    )
    agent = make_sac(make_env("inverted_double_pendulum"), p, seed=0, device="cpu")
    moves = TargetMoves()
    agent.learn(p.total_steps, callback=moves)
    moves._on_step()  # the last update's effect
    return agent, moves.moves


@BACKENDS
def test_with_interval_two_the_target_moves_at_every_other_update(backend):
    agent, moves = learn(interval=2, updates=20, backend=backend)
    assert agent._n_updates == 20
    # Updates are counted from 0: the 1st, 3rd, ... move the targets.
    assert moves == [1, 3, 5, 7, 9, 11, 13, 15, 17, 19]


@BACKENDS
def test_with_interval_one_every_update_moves_it(backend):
    _, moves = learn(interval=1, updates=6, backend=backend)
    assert moves == [1, 2, 3, 4, 5, 6]


@BACKENDS
def test_sb3_counting_ignores_the_interval_in_its_one_update_loop(backend):
    # What SB3's own test does with one gradient step per train() call.
    _, moves = learn(interval=2, counting="call", updates=6, backend=backend)
    assert moves == [1, 2, 3, 4, 5, 6]


@BACKENDS
def test_several_updates_in_one_call_count_across_calls(backend):
    agent, _ = learn(interval=3, updates=4, backend=backend)  # updates 0..3: targets moved at 0 and 3
    before = target_state(agent)
    agent.train(gradient_steps=2, batch_size=8)  # updates 4, 5: neither moves them
    assert np.array_equal(target_state(agent), before)
    agent.train(gradient_steps=1, batch_size=8)  # update 6 moves them
    assert not np.array_equal(target_state(agent), before)
    assert agent._n_updates == 7


def test_an_unknown_counting_is_a_bad_spec():
    with pytest.raises(BadSpec, match="target_update_counting"):
        make_sac(make_env("inverted_double_pendulum"), SacParams(target_update_counting="steps"), seed=0, device="cpu")
