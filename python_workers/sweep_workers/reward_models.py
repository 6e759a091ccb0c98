"""Reward models r̂(s, a): the paper's MLPs and ensembles of them.

Each `forward` calls its submodules' `forward` directly rather than
through `nn.Module.__call__`. With no hooks registered (sweep registers
none) the two compute the same thing, op for op, so values and gradients
are unchanged; but the online loop rewards every env step with one
forward pass on one input, where `__call__`'s bookkeeping around some 30
modules was about a third of the pass (measured with
`benches/reward_inference.py`; PyTorch's `Module._call_impl`).
"""

from __future__ import annotations

import torch
from torch import nn

# The paper's sizes (Appendix "Hyperparameters"): one hidden layer; and
# B-Pref's reward network (PEBBLE, SURF, QPA): three of 256, LeakyReLU.
SIZES = {"medium": [10], "large": [100], "bpref": [256, 256, 256]}
ACTIVATIONS = {"bpref": nn.LeakyReLU}


class RewardMLP(nn.Module):
    """r̂(s, a) = MLP([s, a]); ReLU (or LeakyReLU) hidden layers, optional tanh output."""

    def __init__(self, in_dim: int, hidden: list[int], tanh_output: bool = False, activation=nn.ReLU):
        super().__init__()
        layers: list[nn.Module] = []
        width = in_dim
        for h in hidden:
            layers += [nn.Linear(width, h), activation()]
            width = h
        layers.append(nn.Linear(width, 1))
        if tanh_output:
            layers.append(nn.Tanh())
        self.net = nn.Sequential(*layers)

    def forward(self, obs_act: torch.Tensor) -> torch.Tensor:
        x = obs_act
        for layer in self.net:  # `nn.Sequential.forward`, without `__call__` per layer
            x = layer.forward(x)
        return x.squeeze(-1)


class Ensemble(nn.Module):
    """Members trained separately; r̂ is their mean."""

    def __init__(self, members: list[nn.Module]):
        super().__init__()
        self.members = nn.ModuleList(members)

    def forward(self, obs_act: torch.Tensor) -> torch.Tensor:
        return torch.stack([m.forward(obs_act) for m in self.members]).mean(0)


class Scaled(nn.Module):
    """r̂ times a fixed positive factor: the same rankings and optimal
    policies, a different magnitude (kept as a buffer, so it is saved)."""

    def __init__(self, model: nn.Module, scale: float):
        super().__init__()
        if not scale > 0:
            raise ValueError(f"scale must be positive, got {scale}")
        self.model = model
        self.register_buffer("scale", torch.tensor(float(scale)))

    def forward(self, obs_act: torch.Tensor) -> torch.Tensor:
        return self.model.forward(obs_act) * self.scale


def make_reward_model(
    in_dim: int, size: str = "large", members: int = 1, tanh_output: bool = False, hidden: list[int] | None = None, ensemble: bool = False
) -> nn.Module:
    """`members` MLPs of architecture `size` (its hidden widths, or
    `hidden` in their place with the architecture's activation), each
    with its own initialisation; one member alone is returned as it is
    unless `ensemble` asks for an `Ensemble` of one (online methods read
    `.members`)."""
    if size not in SIZES:
        raise ValueError(f"unknown reward model size {size!r}; known: {', '.join(SIZES)}")
    activation = ACTIVATIONS.get(size, nn.ReLU)
    nets = [RewardMLP(in_dim, hidden or SIZES[size], tanh_output, activation) for _ in range(members)]
    return nets[0] if members == 1 and not ensemble else Ensemble(nets)


def predicted_returns(model: nn.Module, obs_act: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Undiscounted predicted returns of padded trajectories.

    `obs_act` is (..., T, D); `mask` (..., T) marks real steps, so padding
    contributes nothing.
    """
    rewards = model(obs_act)
    if mask is not None:
        rewards = rewards * mask
    return rewards.sum(-1)
