"""`r4`: Ranked Return Regression (the paper's method), offline.

Each update draws B stacks holding one rated trajectory per class, predicts
their (discounted) returns with the reward model, soft-ranks them within
each stack and regresses the soft ranks onto the ranks of the classes
(rMSE). The rest of the pipeline is `offline.py`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from .. import offline
from ..losses import rmse_loss
from ..params import Positive, parse
from ..protocol_choices import ProtocolName, resolve
from ..protocol import Events, Job
from ..raters import RatedSet, stacks
from ..sac import SacParams


@dataclass
class R4Params:
    """Every offline R4 setting (the pipeline's fields: `offline.PipelineParams`)."""

    rater: offline.RaterParams = field(default_factory=offline.RaterParams)
    reward: offline.RewardParams = field(default_factory=offline.RewardParams)
    sac: SacParams = field(default_factory=SacParams)
    eval_seed_offset: int = 1000
    """SAC runs on env/agent seed `seed + eval_seed_offset`, unseen by the dataset."""
    protocol: ProtocolName = ""
    """`paper`, `reference` or "": where the paper's text and the reference
    code differ, which every choice not set on its own follows
    (`protocol_choices.py`; "": each at its own default)."""
    strength: Positive = 1.0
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
