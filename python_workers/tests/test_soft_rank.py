"""Soft ranks against their definition and the published worked values
(fast-soft-sort README; Blondel et al. 2020)."""

import itertools

import pytest
import torch

from sweep_workers.soft_rank import hard_rank, soft_rank


def close(a, b, tol=1e-9):
    return torch.allclose(torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64), atol=tol)


def test_published_worked_values():
    x = torch.tensor([[5.0, 1.0, 2.0], [2.0, 1.0, 5.0]], dtype=torch.float64)
    assert close(soft_rank(x, 2.0), [[3, 1.25, 1.75], [1.75, 1.25, 3]])
    assert close(soft_rank(x, 1.0), [[3, 1, 2], [2, 1, 3]])


@pytest.mark.parametrize(
    "x, eps, expected",
    [
        ([3.2, 1.0, 4.5], 2.0, [2.15, 1.05, 2.80]),
        ([0.1, 0.2, 0.3], 1.0, [1.9, 2.0, 2.1]),
        ([1.0, 2.0, 3.0, 4.0], 2.0, [1.75, 2.25, 2.75, 3.25]),
    ],
)
def test_more_known_values(x, eps, expected):
    assert close(soft_rank(torch.tensor(x, dtype=torch.float64), eps), expected)


def test_equals_hard_rank_when_every_gap_exceeds_the_strength():
    g = torch.Generator().manual_seed(0)
    for _ in range(50):
        n = int(torch.randint(2, 15, (1,), generator=g))
        x = torch.randn(n, generator=g, dtype=torch.float64) * 10
        gaps = x.sort().values.diff()
        eps = float(gaps.min()) * 0.99
        assert close(soft_rank(x, eps), hard_rank(x)), x


def test_class_indices_at_strength_one_are_one_to_k():
    for k in range(2, 21):
        assert close(soft_rank(torch.arange(k, dtype=torch.float64), 1.0), torch.arange(1, k + 1))


def test_ties_get_averaged_ranks():
    assert close(soft_rank(torch.tensor([1.0, 1.0, 3.0], dtype=torch.float64), 0.5), [1.5, 1.5, 3])
    assert close(hard_rank(torch.tensor([2.0, 7.0, 2.0, 2.0])), [2, 4, 2, 2])


def test_large_strength_tends_to_the_mean_rank():
    x = torch.tensor([3.2, 1.0, 4.5], dtype=torch.float64)
    assert close(soft_rank(x, 1e6), [2, 2, 2], tol=1e-5)


def test_is_a_projection_onto_the_permutahedron():
    # The soft rank of θ is the point of the permutahedron P(1..n) closest
    # to θ/ε; its entries sum to n(n+1)/2 and every top-k sum is bounded.
    g = torch.Generator().manual_seed(1)
    for _ in range(20):
        n = 6
        x = torch.randn(n, generator=g, dtype=torch.float64)
        r = soft_rank(x, 0.7)
        assert abs(float(r.sum()) - n * (n + 1) / 2) < 1e-9
        for k in range(1, n):
            assert float(r.sort(descending=True).values[:k].sum()) <= sum(range(n, n - k, -1)) + 1e-9
        # No vertex of the permutahedron is closer to θ/ε than r: check
        # against the optimality of every permutation (a necessary check).
        theta = x / 0.7
        d = float(((r - theta) ** 2).sum())
        for perm in itertools.permutations(range(1, n + 1)):
            assert d <= float(((torch.tensor(perm, dtype=torch.float64) - theta) ** 2).sum()) + 1e-9


def test_gradient_matches_finite_differences_where_ranks_are_soft():
    g = torch.Generator().manual_seed(2)
    for eps in (0.5, 2.0, 10.0):
        x = torch.randn(4, 7, generator=g, dtype=torch.float64, requires_grad=True)
        weights = torch.randn(4, 7, generator=g, dtype=torch.float64)
        (soft_rank(x, eps) * weights).sum().backward()
        analytic = x.grad.clone()
        numeric = torch.zeros_like(analytic)
        h = 1e-6
        with torch.no_grad():
            for i in range(4):
                for j in range(7):
                    xp, xm = x.clone(), x.clone()
                    xp[i, j] += h
                    xm[i, j] -= h
                    numeric[i, j] = ((soft_rank(xp, eps) - soft_rank(xm, eps)) * weights).sum() / (2 * h)
        assert close(analytic, numeric, tol=1e-6), (eps, analytic, numeric)
        assert analytic.abs().max() > 1e-3, "the ranks were soft, so the gradient must not vanish"


def test_gradcheck():
    x = torch.tensor([[3.2, 1.0, 4.5, 3.0], [0.1, 0.2, 0.3, 0.25]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda v: soft_rank(v, 2.0), (x,))


def test_gradient_is_zero_at_hard_ranks():
    x = torch.tensor([3.2, 1.0, 4.5], requires_grad=True)
    soft_rank(x, 1.0)[0].backward()
    assert close(x.grad, [0, 0, 0])


def test_rejects_bad_input():
    with pytest.raises(ValueError):
        soft_rank(torch.zeros(3), 0.0)
    with pytest.raises(ValueError):
        soft_rank(torch.zeros(2, 2, 2), 1.0)
