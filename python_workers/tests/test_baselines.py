"""The preference and rating baselines' details that their reference code
fixes: crops of one length per pair (SURF, QPA), QPA's 20 crops per pair,
its cumulative-accuracy stop and when its hybrid replay runs, SURF's
unlabelled buffer, B-Pref's tie label, and online RbRL's setup."""

from collections import deque
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch

from sweep_workers import learners
from sweep_workers.methods import surf
from sweep_workers.learners import Crops, PreferenceLearner, TrainParams
from sweep_workers.methods.surf import SemiSupervised, SurfLearner
from sweep_workers.online import FeedbackLoop, ScheduleParams, make_ensemble
from sweep_workers.replay import OnlineReplayBuffer
from sweep_workers.sac_backend import Sb3Backend
from sweep_workers.reward_models import Scaled
from sweep_workers.segments import Episode
from sweep_workers.teachers import PreferenceTeacher, PreferenceTeacherParams, RatingTeacherParams


class Ones(torch.nn.Module):
    """r̂ = 1 at every step, so a window's sum is its length."""

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(()))

    def forward(self, x):
        return torch.ones(x.shape[:-1]) + 0 * self.w


class Feature(torch.nn.Module):
    """r̂(x) = w · x[..., 0]."""

    def __init__(self, w: float):
        super().__init__()
        self.w = w
        self.dummy = torch.nn.Parameter(torch.zeros(()))

    def forward(self, x):
        return self.w * x[..., 0] + 0 * self.dummy


def captured_pairs(monkeypatch, learner: PreferenceLearner) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """Trains `learner` and returns every (first sums, second sums, labels) its losses saw."""
    seen = []
    original = learners.bradley_terry_loss

    def spy(first, second, p_first, reduction="mean"):
        seen.append((first.detach(), second.detach(), p_first.detach()))
        return original(first, second, p_first, reduction)

    for module in (learners, surf):  # the labelled loss, and SURF's unlabelled one
        monkeypatch.setattr(module, "bradley_terry_loss", spy)
    learner.train()
    return seen


def pairs(n: int, stored: int, dim: int = 3, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, stored, dim, generator=g), torch.randn(n, stored, dim, generator=g)


# --- crops -------------------------------------------------------------------


def test_surf_crops_both_sides_of_every_pair_to_one_length(monkeypatch):
    # SURF: segment 50 stored with 5 extra steps either side, crops 45-55.
    learner = SurfLearner(
        [Ones()],
        TrainParams(epochs=3, batch=16, counting="passes", stop_accuracy=2.0),
        length=50,
        window=5,
        crops=Crops(45, 55),
        semi=SemiSupervised(threshold=0.99, ratio=2),
    )
    first, second = pairs(40, 60)
    learner.add(first, second, np.ones(40))
    learner.add_unlabelled(*pairs(100, 60, seed=1))
    seen = captured_pairs(monkeypatch, learner)
    labelled, unlabelled = seen[0::2], seen[1::2]
    assert len(labelled) == len(unlabelled) == 9  # 3 passes of 3 batches
    for s1, s2, _ in labelled + unlabelled:
        assert torch.equal(s1, s2), "each pair's two windows have one length"
        assert s1.min() >= 45 and s1.max() <= 55
    lengths = torch.cat([s1 for s1, _, _ in labelled])
    assert len(torch.unique(lengths)) > 5, "lengths still vary from pair to pair"


def test_qpa_crops_both_sides_of_every_pair_to_one_length(monkeypatch):
    learner = PreferenceLearner(
        [Ones()], TrainParams(epochs=4, batch=8, counting="passes", stop_accuracy=2.0), length=50, crops=Crops(35, 45)
    )
    learner.add(*pairs(8, 50), np.ones(8))
    seen = captured_pairs(monkeypatch, learner)
    assert len(seen) == 4
    for s1, s2, _ in seen:
        assert torch.equal(s1, s2)
        assert s1.min() >= 35 and s1.max() <= 45


def test_qpa_counts_each_pair_as_twenty_crops_of_one_length(monkeypatch):
    learner = PreferenceLearner(
        [Ones()], TrainParams(epochs=1, batch=8, counting="passes", stop_accuracy=2.0), length=50, crops=Crops(35, 45, copies=20)
    )
    first, second = pairs(8, 50)
    labels = np.array([1, 0, 1, 1, 0, 0, 1, 0], dtype=float)
    learner.add(first, second, labels)
    ((s1, s2, y),) = captured_pairs(monkeypatch, learner)
    assert s1.shape == (8 * 20,)
    assert torch.equal(s1, s2)
    assert s1.min() >= 35 and s1.max() <= 45
    # The labels follow their pairs through the copies.
    order_free = sorted(y.reshape(20, 8).sum(0).tolist())
    assert order_free == [0.0] * 4 + [20.0] * 4


def test_crop_starts_are_independent_within_a_pair():
    start_1, start_2, length = Crops(35, 45).draw(4000, 50, torch.Generator().manual_seed(0))
    assert (start_1 + length <= 50).all() and (start_2 + length <= 50).all()
    assert (start_1 != start_2).float().mean() > 0.8


# --- stopping ------------------------------------------------------------------


def separable(n: int = 10):
    first, second = pairs(n, 5)
    first[:, :, 0], second[:, :, 0] = 1.0, -1.0  # r̂ = x0 prefers the first side by 10
    return first, second


@pytest.mark.parametrize("rule, steps", [("pass", 3), ("cumulative", 1)])
def test_an_update_stops_as_its_rule_says(rule, steps):
    # 10 pairs in batches of 4: a pass is 3 steps. The member already ranks
    # every pair right: B-Pref's rule waits for the end of a pass, QPA's
    # stops after the first step.
    learner = PreferenceLearner([Feature(1.0)], TrainParams(epochs=50, batch=4, stop_accuracy=0.97, stop_rule=rule), length=5)
    learner.add(*separable(), np.ones(10))
    assert learner.train()["gradient_steps"] == steps


def test_the_cumulative_rule_counts_every_batch_of_the_update():
    # All pairs wrong at first: accuracy so far stays 0, so it never stops.
    learner = PreferenceLearner(
        [Feature(1.0)], TrainParams(epochs=2, batch=4, stop_accuracy=0.98, stop_rule="cumulative", learning_rate=0.0), length=5
    )
    learner.add(*separable(), np.zeros(10))
    assert learner.train()["gradient_steps"] == 6


# --- QPA's hybrid replay -----------------------------------------------------


class Quiet:
    def emit(self, *a, **k):
        pass

    def metric(self, *a, **k):
        pass

    def progress(self, *a, **k):
        pass


class Asks:
    def query(self, pool, n, recent):
        return {"asked": n, "answered": n}

    def train(self):
        return {"loss": None}


def test_hybrid_replay_runs_from_the_first_reward_update_until_the_budget_is_spent():
    obs_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    buffer = OnlineReplayBuffer(100, obs_space, gym.spaces.Box(-1, 1, (1,), np.float32), device="cpu")
    for i in range(20):
        buffer.add(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 1)), np.zeros(1), np.array([False]), [{}])
    from sweep_workers.methods.qpa import QpaParams

    p = QpaParams(unsupervised_steps=500, reset_critic=False, schedule=ScheduleParams(first=1000, interval=100, per_query=2, budget=4))
    pool = deque([Episode(np.zeros((20, 3), np.float32), np.zeros(20, np.float32))])
    sac = Sb3Backend(SimpleNamespace(num_timesteps=0, replay_buffer=buffer, batch_size=8))
    loop = FeedbackLoop(Quiet(), p, Asks(), Scaled(Feature(1.0), 1.0), pool, sac)
    assert buffer.intrinsic is not None and buffer.recent_fraction == 0.0, "pre-training samples uniformly"
    loop.after_round(1000)
    assert loop.used == 2 and buffer.recent_fraction == 0.5
    loop.after_round(1100)
    assert loop.used == 4 and buffer.recent_fraction == 0.0


# --- SURF's unlabelled buffer, B-Pref's ties ----------------------------------


def test_surfs_unlabelled_buffer_keeps_more_than_ten_thousand_pairs():
    learner = SurfLearner([Ones()], TrainParams(), length=2, semi=SemiSupervised())
    for _ in range(3):
        learner.add_unlabelled(torch.zeros(5000, 2, 1), torch.zeros(5000, 2, 1))
    assert len(learner.u_first) == 15_000


def test_a_tie_is_the_first_segments_as_in_b_pref():
    same = np.array([[0.5, 0.5]]), np.array([[0.25, 0.75]])
    _, labels = PreferenceTeacher(PreferenceTeacherParams()).label(*same, np.random.default_rng(0))
    assert labels.tolist() == [1.0]
    _, labels = PreferenceTeacher(PreferenceTeacherParams(tie="half")).label(*same, np.random.default_rng(0))
    assert labels.tolist() == [0.5]


def test_qpa_states_its_own_pretraining_and_critic_reset():
    from sweep_workers.methods.qpa import QpaParams

    own = QpaParams.__annotations__
    assert "unsupervised_steps" in own and "reset_critic" in own
    assert (QpaParams().unsupervised_steps, QpaParams().reset_critic) == (9000, True)


# --- online RbRL ---------------------------------------------------------------


def test_online_rbrl_asks_its_first_query_uniformly_then_by_disagreement():
    pool = [Episode(np.full((30, 3), float(v), np.float32), np.full(30, v / 30, np.float32)) for v in range(10)]
    from sweep_workers.methods.rbrl_online import RbRLOnline, RbRLOnlineParams

    p = RbRLOnlineParams(segment=10, teacher=RatingTeacherParams(start_edges=[0, 250, 500, 750, 1000]))
    feedback = RbRLOnline(p, [Feature(1.0), Feature(-1.0)], np.random.default_rng(0), seed=0)
    assert [feedback.query(pool, 4, [])["selection"] for _ in range(3)] == ["uniform", "disagreement", "disagreement"]


def test_online_rbrl_pretrains_first_and_asks_from_ten_episodes_with_its_own_net():
    from sweep_workers.methods.rbrl_online import RbRLOnlineParams

    p = RbRLOnlineParams()
    loop = FeedbackLoop(Quiet(), p, Asks(), Scaled(Feature(1.0), 1.0), deque(), Sb3Backend(SimpleNamespace(replay_buffer=SimpleNamespace())))
    # 1000 seed steps and 9000 of pre-training: ten 1000-step DMC episodes.
    assert loop.schedule.next == 10_000
    assert p.reset_critic
    ensemble = make_ensemble(30, p.reward_net)
    assert len(ensemble.members) == 3
    widths = [m.out_features for m in ensemble.members[0].net if isinstance(m, torch.nn.Linear)]
    assert widths == [256, 256, 256, 1]
    assert isinstance(ensemble.members[0].net[-1], torch.nn.Tanh)
