"""R4's rMSE and RbRL's rating cross-entropy on hand-checked examples."""

import math

import torch

from sweep_workers.losses import rbrl_boundaries, rbrl_loss, rmse_loss
from sweep_workers.reward_models import make_reward_model, predicted_returns


def test_rmse_is_zero_at_the_true_ordering_and_positive_otherwise():
    classes = torch.arange(4, dtype=torch.float64).repeat(3, 1)
    good = torch.tensor([[0.0, 5.0, 9.0, 20.0]] * 3, dtype=torch.float64)
    assert float(rmse_loss(good, classes)) == 0.0
    swapped = good[:, [1, 0, 2, 3]]
    # Ranks [2, 1, 3, 4] against [1, 2, 3, 4]: (1 + 1) / 4.
    assert math.isclose(float(rmse_loss(swapped, classes)), 0.5)


def test_rmse_gradient_pushes_a_misranked_pair_apart():
    classes = torch.tensor([[0.0, 1.0]])
    pred = torch.tensor([[0.3, 0.0]], requires_grad=True)  # wrong order, and close: soft
    rmse_loss(pred, classes, strength=1.0).backward()
    assert pred.grad[0, 0] > 0 and pred.grad[0, 1] < 0  # descent lowers the first, raises the second


def test_rbrl_boundaries_follow_label_counts():
    # x sorted: 0, .1, .2, .5, .9, 1; labels: two of class 0, three of class 1, one of class 2.
    x = torch.tensor([0.5, 0.0, 1.0, 0.1, 0.9, 0.2])
    labels = torch.tensor([1, 0, 2, 0, 1, 1])
    b = rbrl_boundaries(x, labels, 3)
    assert torch.allclose(b, torch.tensor([0.1, 0.9, 1.0]))
    # A leading empty class gets zero width instead of wrapping to the max.
    b = rbrl_boundaries(x, torch.tensor([1, 1, 2, 1, 2, 2]), 3)
    assert float(b[0]) == 0.0


def test_rbrl_loss_by_hand():
    pred = torch.tensor([0.0, 1.0, 2.0, 4.0])  # normalized: 0, .25, .5, 1
    labels = torch.tensor([0, 0, 1, 1])
    bounds = rbrl_boundaries((pred - 0) / 4, labels, 2)
    assert torch.allclose(bounds, torch.tensor([0.25, 1.0]))
    # By hand, x = (0, .25, .5, 1), Q_i(x) = -30 (x - lower_i)(x - upper_i)
    # on [0, .25] and [.25, 1]: Q = (0, -7.5), (0, 0), (-3.75, 3.75),
    # (-22.5, 0); the cross-entropy of labels (0, 0, 1, 1) per item is
    # log(1 + e^-7.5), log 2, log(1 + e^-7.5), log(1 + e^-22.5).
    expected = (2 * math.log1p(math.exp(-7.5)) + math.log(2) + math.log1p(math.exp(-22.5))) / 4
    assert math.isclose(float(rbrl_loss(pred, labels, 2)), expected, rel_tol=1e-6)
    assert math.isclose(expected, 0.1735633, rel_tol=1e-6)
    # With fixed boundaries, predictions inside their class's interval lose
    # less than the same predictions swapped between classes.
    fixed = torch.tensor([0.5, 1.0])
    inside = torch.tensor([0.0, 0.2, 0.7, 1.0])
    swapped = torch.tensor([0.7, 1.0, 0.0, 0.2])
    assert rbrl_loss(inside, labels, 2, boundaries=fixed) < rbrl_loss(swapped, labels, 2, boundaries=fixed)


def test_rbrl_loss_survives_equal_predictions():
    assert torch.isfinite(rbrl_loss(torch.zeros(5), torch.tensor([0, 1, 1, 2, 2]), 3))


def test_reward_model_sizes_and_masked_returns():
    torch.manual_seed(0)
    model = make_reward_model(4, "medium", members=3, tanh_output=True)
    obs_act = torch.randn(2, 5, 4)
    mask = torch.tensor([[1, 1, 1, 0, 0], [1, 1, 1, 1, 1]], dtype=torch.float32)
    full = predicted_returns(model, obs_act)
    masked = predicted_returns(model, obs_act, mask)
    assert torch.isclose(masked[1], full[1])
    assert torch.isclose(masked[0], model(obs_act[0, :3]).sum())
    assert all(m.net[0].out_features == 10 for m in model.members)
