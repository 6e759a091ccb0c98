"""Reward learning on a synthetic dataset whose true reward is known: the
R4 loss must recover the ordering, an ensemble must train every member,
and the scaling SAC sees must keep every ranking."""

import numpy as np
import pytest
import torch

from sweep_workers import datasets, offline
from sweep_workers.losses import rmse_loss
from sweep_workers.raters import balanced_sample, classify, stacks
from sweep_workers.reward_models import Ensemble, Scaled


class Quiet:
    def metric(self, *a, **k):
        pass

    def progress(self, *a, **k):
        pass


def synthetic(n=120, length=20, dim=3, seed=0):
    """Episodes whose per-step true reward is the first feature."""
    rng = np.random.default_rng(seed)
    level = rng.uniform(-1, 1, n)
    obs_act = np.concatenate([np.c_[lv + 0.1 * rng.normal(size=(length, 1)), rng.normal(size=(length, dim - 1))] for lv in level])
    offsets = np.arange(n + 1) * length
    returns = obs_act[:, 0].reshape(n, length).sum(1)
    data = datasets.Dataset(torch.from_numpy(obs_act.astype(np.float32)), offsets, returns, returns)
    edges = list(np.quantile(returns, [0, 0.25, 0.5, 0.75, 1.0]))
    edges[-1] += 1e-6
    rated = balanced_sample(classify(returns, edges), 4, 200, rng)
    return data, rated


def r4_sample(rated, batch, rng):
    return stacks(rated, batch, rng), torch.arange(rated.n_classes, dtype=torch.float32).repeat(batch, 1)


def learn(members=1, ood=0.0, updates=300, tanh=False):
    torch.manual_seed(0)
    data, rated = synthetic()
    p = offline.RewardParams(model="medium", members=members, updates=updates, ood=ood, tanh_output=tanh, learning_rate=1e-2)
    model = offline.learn_reward(Quiet(), data, rated, p, r4_sample, lambda pr, lb, n: rmse_loss(pr, lb, 1.0), np.random.default_rng(0))
    with torch.no_grad():
        pred = datasets.predicted_returns(model, data, np.arange(data.n_episodes), None).numpy()
    return model, data, offline.tac(data.returns, pred)


def test_r4_recovers_the_ordering_of_a_known_reward():
    _, _, tac = learn()
    assert tac > 0.8


def test_an_ensemble_trains_every_member():
    model, data, tac = learn(members=3)
    assert isinstance(model, Ensemble) and len(model.members) == 3
    with torch.no_grad():
        for member in model.members:
            pred = datasets.predicted_returns(member, data, np.arange(data.n_episodes), None).numpy()
            assert offline.tac(data.returns, pred) > 0.7
    assert tac > 0.8


def test_the_ood_term_lowers_the_reward_off_the_data():
    torch.manual_seed(1)
    far = torch.full((256, 3), 3.0)  # inside the data's box corners, where no episode went
    base, _, _ = learn(updates=200, tanh=True)
    ood, _, tac = learn(updates=200, tanh=True, ood=1.0)
    with torch.no_grad():
        assert ood(far).mean() < base(far).mean()
    assert tac > 0.6


def test_scaling_keeps_every_ranking():
    model, data, _ = learn(updates=50)
    scaled = Scaled(model, 7.5)
    with torch.no_grad():
        a = datasets.predicted_returns(model, data, np.arange(data.n_episodes), None).numpy()
        b = datasets.predicted_returns(scaled, data, np.arange(data.n_episodes), None).numpy()
    assert np.allclose(b, 7.5 * a, rtol=1e-5)
    assert offline.tac(a, b) == pytest.approx(1.0)
    assert "scale" in scaled.state_dict()


@pytest.mark.parametrize("size,hidden", [("large", []), ("bpref", [16, 16, 16])])
def test_forward_without_module_call_is_pytorchs_own_composition_bit_for_bit(size, hidden):
    # The reward models call their submodules' `forward` directly (the
    # online loop runs one forward per env step); the reference is the
    # same modules composed by PyTorch's own `nn.Module.__call__` and
    # `nn.Sequential`: one input as the loop gives it, and a batch with its
    # gradients as training does.
    from sweep_workers.reward_models import make_reward_model

    torch.manual_seed(0)
    model = Scaled(make_reward_model(7, size, 3, True, hidden=hidden, ensemble=True), 0.37)

    def reference(x):
        return torch.stack([member.net(x).squeeze(-1) for member in model.model.members]).mean(0) * model.scale

    for x in (torch.randn(7), torch.randn(64, 7)):
        assert torch.equal(model(x), reference(x))
    x = torch.randn(64, 7)
    model(x).sum().backward()
    ours = [p.grad.clone() for p in model.parameters()]
    model.zero_grad()
    reference(x).sum().backward()
    assert all(torch.equal(a, p.grad) for a, p in zip(ours, model.parameters()))
