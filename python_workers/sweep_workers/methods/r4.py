"""`r4`: Ranked Return Regression (the paper's method), offline.

Each update draws B stacks holding one rated trajectory per class, predicts
their (discounted) returns with the reward model, soft-ranks them within
each stack and regresses the soft ranks onto the ranks of the classes
(rMSE). The rest of the pipeline is `offline.py`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .. import offline
from ..losses import rmse_loss
from ..params import parse
from ..protocol_choices import resolve
from ..protocol import Events, Job
from ..raters import RatedSet, stacks


@dataclass
class R4Params(offline.OfflineParams):
    strength: float = 1.0
    """Soft-rank regularization strength ε (paper: 1.0)."""


def run(job: Job, events: Events) -> dict:
    params = resolve(parse(R4Params, job.params), job.params, "r4")

    def sample(rated: RatedSet, batch: int, rng: np.random.Generator):
        episodes = stacks(rated, batch, rng)  # (B, K), column k from class k
        present = [c for c in range(rated.n_classes) if np.any(rated.classes == c)]
        labels = torch.tensor(present, dtype=torch.float32).repeat(batch, 1)
        return episodes, labels

    def loss(pred: torch.Tensor, labels: torch.Tensor, n_classes: int) -> torch.Tensor:
        return rmse_loss(pred, labels, params.strength)

    return offline.run(job, events, params, sample, loss)
