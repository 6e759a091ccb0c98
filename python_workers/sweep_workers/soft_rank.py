"""Differentiable soft ranks (Blondel et al., 2020, "Fast Differentiable
Sorting and Ranking"), l2 regularization, with an exact backward pass.

The soft rank of a vector θ with strength ε is the Euclidean projection of
θ/ε onto the permutahedron of w = (n, n-1, ..., 1). Sorting s = θ/ε in
decreasing order reduces the projection to a decreasing isotonic
regression, solved exactly by pool-adjacent-violators (PAV):

    v* = argmin_{v_1 >= ... >= v_n} ½ ||v - (s - w)||²,   rank_sorted = s - v*

Ranks are 1-based and ascending: the smallest value gets rank 1. When every
gap between consecutive sorted values is at least ε, the soft rank equals
the hard rank (and its gradient is zero); closer values are pooled toward
their mean rank, which is what makes the rank differentiable. Ties get
averaged ranks.

The Jacobian of v* is block-diagonal with each PAV block averaging its
entries, so the vector-Jacobian product of the rank is
`g - blockmean(g)` in sorted order, scaled by 1/ε.

torchsort and fast-soft-sort are not installable as plain wheels here, so
this is a small self-contained implementation. Rows are independent; PAV
runs in plain Python per row, which is fast at the sizes rank losses use
(stacks of 2-20 trajectories).
"""

from __future__ import annotations

import torch


def _pav_decreasing(y: list[float]) -> tuple[list[float], list[int]]:
    """Decreasing isotonic regression of `y`; returns the fit and the size of
    each block, in order."""
    sums: list[float] = []
    counts: list[int] = []
    for value in y:
        sums.append(value)
        counts.append(1)
        # Merge while the previous block's mean is below the last one's:
        # a decreasing fit must not go up.
        while len(sums) > 1 and sums[-2] * counts[-1] < sums[-1] * counts[-2]:
            s, c = sums.pop(), counts.pop()
            sums[-1] += s
            counts[-1] += c
    fit: list[float] = []
    for s, c in zip(sums, counts):
        fit.extend([s / c] * c)
    return fit, counts


def _soft_rank_rows(theta: list[list[float]]) -> tuple[list[list[float]], list[tuple[list[int], list[int]]]]:
    """Soft ranks of each row of already-scaled values, plus what the
    backward pass needs: each row's sort order and PAV block sizes."""
    out = []
    saved = []
    for row in theta:
        n = len(row)
        order = sorted(range(n), key=lambda i: -row[i])
        s = [row[i] for i in order]
        fit, blocks = _pav_decreasing([s[k] - (n - k) for k in range(n)])
        ranks = [0.0] * n
        for k, i in enumerate(order):
            ranks[i] = s[k] - fit[k]
        out.append(ranks)
        saved.append((order, blocks))
    return out, saved


class _SoftRank(torch.autograd.Function):
    @staticmethod
    def forward(ctx, values: torch.Tensor, strength: float) -> torch.Tensor:
        theta = (values.detach().to(torch.float64) / strength).cpu().tolist()
        ranks, saved = _soft_rank_rows(theta)
        ctx.saved = saved
        ctx.strength = strength
        return torch.tensor(ranks, dtype=values.dtype, device=values.device)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        g = grad.detach().to(torch.float64).cpu().tolist()
        out = []
        for row, (order, blocks) in zip(g, ctx.saved):
            sorted_g = [row[i] for i in order]
            result = [0.0] * len(row)
            k = 0
            for size in blocks:
                mean = sum(sorted_g[k : k + size]) / size
                for j in range(k, k + size):
                    result[order[j]] = (sorted_g[j] - mean) / ctx.strength
                k += size
            out.append(result)
        return torch.tensor(out, dtype=grad.dtype, device=grad.device), None


def soft_rank(values: torch.Tensor, strength: float = 1.0) -> torch.Tensor:
    """Soft ranks along the last dimension of a 1-D or 2-D tensor."""
    if strength <= 0:
        raise ValueError(f"regularization strength must be positive, got {strength}")
    if values.dim() == 1:
        return _SoftRank.apply(values.unsqueeze(0), strength).squeeze(0)
    if values.dim() != 2:
        raise ValueError(f"soft_rank takes a 1-D or 2-D tensor, got shape {tuple(values.shape)}")
    return _SoftRank.apply(values, strength)


def hard_rank(values: torch.Tensor) -> torch.Tensor:
    """1-based ascending ranks along the last dimension, ties averaged."""
    order = values.argsort(dim=-1)
    ranks = torch.empty_like(values, dtype=torch.float64)
    ranks.scatter_(-1, order, torch.arange(1, values.shape[-1] + 1, dtype=torch.float64).expand_as(values).clone())
    # Average the ranks of equal values.
    flat_v, flat_r = values.reshape(-1, values.shape[-1]), ranks.reshape(-1, values.shape[-1])
    for v, r in zip(flat_v, flat_r):
        for value in v.unique():
            mask = v == value
            if mask.sum() > 1:
                r[mask] = r[mask].mean()
    return ranks.to(values.dtype)
