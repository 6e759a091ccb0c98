"""Reward-learning losses on predicted returns.

`rmse_loss` is R4's ranking mean squared error and `l2_penalty` its L2
term; `rbrl_loss` is RbRL's rating cross-entropy (White et al., AAAI
2024); `bradley_terry_loss` is the preference loss of PEBBLE, SURF and QPA. All take predicted (segment or
trajectory) returns, so they work offline and online alike.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .soft_rank import soft_rank


def rmse_loss(pred_returns: torch.Tensor, classes: torch.Tensor, strength: float = 1.0) -> torch.Tensor:
    """R4's rMSE over stacks.

    `pred_returns` and `classes` are (B, K): each row is a stack of K
    trajectories (one per rating class, in the paper) with their predicted
    returns and their class indices. The loss is the mean over all B·K
    entries of (softrank(Ĝ_b)_k - softrank(c_b)_k)². As in the reference
    code, the target is the soft rank of the class indices with the same
    strength, which for unit-spaced classes and ε <= 1 is exactly 1..K.
    """
    if pred_returns.shape != classes.shape or pred_returns.dim() != 2:
        raise ValueError(f"expected matching (B, K) tensors, got {tuple(pred_returns.shape)} and {tuple(classes.shape)}")
    target = soft_rank(classes.to(pred_returns.dtype), strength).detach()
    return F.mse_loss(soft_rank(pred_returns, strength), target)


def rbrl_boundaries(x: torch.Tensor, labels: torch.Tensor, n_classes: int, empty_class: str = "zero") -> torch.Tensor:
    """Class boundaries B_0 < ... < B_{K-1} on normalized returns `x`, from
    the label counts of the batch (the reference code's rule): B_i is the
    sorted x at position n_0 + ... + n_i - 1, and the last bound is 1.

    Where the reference indexes position -1 for a leading empty class (and
    so takes the maximum), `empty_class="zero"` takes 0: an empty class gets
    zero width; `"max"` takes the maximum, as the reference (RbRL
    `reward_model.py:781`). No gradient flows through the boundaries, as in
    the reference.
    """
    if empty_class not in ("zero", "max"):
        raise ValueError(f"empty_class: {empty_class!r}; use zero or max")
    x_sorted = x.detach().sort().values
    counts = torch.bincount(labels, minlength=n_classes)[:n_classes]
    cum = counts.cumsum(0)
    bounds = torch.zeros(n_classes, dtype=x.dtype)
    for i in range(n_classes - 1):
        bounds[i] = x_sorted[cum[i] - 1] if cum[i] > 0 else (0.0 if empty_class == "zero" else x_sorted[-1])
    bounds[n_classes - 1] = 1.0
    return bounds


def rbrl_loss(
    pred_returns: torch.Tensor,
    labels: torch.Tensor,
    n_classes: int,
    k: float = 30.0,
    boundaries: torch.Tensor | None = None,
    empty_class: str = "zero",
) -> torch.Tensor:
    """RbRL's rating cross-entropy for N rated segments.

    Predicted returns are min-max normalized to [0, 1] over the batch; class
    i scores Q_i(x) = -k (x - B_{i-1})(x - B_i) with B_{-1} = 0, positive
    inside its interval; the loss is the cross-entropy of softmax(Q) against
    the labels. `boundaries` fixes the B_i instead of deriving them from the
    label counts.
    """
    return F.cross_entropy(rbrl_scores(pred_returns, labels, n_classes, k, boundaries, empty_class), labels)


def rbrl_scores(
    pred_returns: torch.Tensor,
    labels: torch.Tensor,
    n_classes: int,
    k: float = 30.0,
    boundaries: torch.Tensor | None = None,
    empty_class: str = "zero",
) -> torch.Tensor:
    """The (N, K) class scores Q_i of `rbrl_loss`; their argmax is the
    predicted rating."""
    span = pred_returns.max() - pred_returns.min()
    # The reference divides by the span unguarded; equal predictions (a
    # fresh model on a tiny batch) would give NaN.
    x = (pred_returns - pred_returns.min()) / span.clamp_min(1e-12)
    upper = boundaries if boundaries is not None else rbrl_boundaries(x, labels, n_classes, empty_class)
    lower = torch.cat([torch.zeros(1, dtype=upper.dtype), upper[:-1]])
    return -k * (x[:, None] - lower[None, :]) * (x[:, None] - upper[None, :])


def bradley_terry_loss(first: torch.Tensor, second: torch.Tensor, p_first: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
    """Cross-entropy of P(first ≻ second) = σ(R̂_1 − R̂_2) (Bradley–Terry)
    against soft targets `p_first` (1, 0, or ½ for "equally good")."""
    logit = first - second
    loss = F.binary_cross_entropy_with_logits(logit, p_first.to(logit.dtype), reduction="none")
    return loss.mean() if reduction == "mean" else loss


def l2_penalty(member: torch.nn.Module, pred_returns: torch.Tensor, beta: float, form: str = "returns") -> torch.Tensor:
    """R4's L2 term, in the form `form` names: `returns`, β·mean(R̂²) over
    the predicted returns (the paper's text, r4-paper.tex, "Ranked Return
    Regression"); `params`, β·Σ‖θ‖ over the member's parameter tensors
    (the R4 code's `l2_lambda`)."""
    if form == "returns":
        return beta * (pred_returns**2).mean()
    if form == "params":
        return beta * sum(w.norm() for w in member.parameters())
    raise ValueError(f"l2_form: {form!r}; use returns or params")
