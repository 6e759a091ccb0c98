"""The preference and rating baselines' details that their reference code
fixes: crops of one length per pair (SURF, QPA)."""

import numpy as np
import torch

from sweep_workers import learners
from sweep_workers.learners import Crops, PreferenceLearner, SemiSupervised, TrainParams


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

    monkeypatch.setattr(learners, "bradley_terry_loss", spy)
    learner.train()
    return seen


def pairs(n: int, stored: int, dim: int = 3, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, stored, dim, generator=g), torch.randn(n, stored, dim, generator=g)


# --- crops -------------------------------------------------------------------


def test_surf_crops_both_sides_of_every_pair_to_one_length(monkeypatch):
    # SURF: segment 50 stored with 5 extra steps either side, crops 45-55.
    learner = PreferenceLearner(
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


def test_crop_starts_are_independent_within_a_pair():
    start_1, start_2, length = Crops(35, 45).draw(4000, 50, torch.Generator().manual_seed(0))
    assert (start_1 + length <= 50).all() and (start_2 + length <= 50).all()
    assert (start_1 != start_2).float().mean() > 0.8


