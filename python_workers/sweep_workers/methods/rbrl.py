"""`rbrl`: Rating-based RL (White et al., AAAI 2024), offline.

Each update rates B·K trajectories drawn from the rated set (the data of B
R4 stacks), normalizes their predicted returns to [0, 1], derives class
boundaries from the label counts and minimizes the rating cross-entropy.
The rest of the pipeline is `offline.py`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch

from .. import offline
from ..losses import rbrl_loss
from ..params import parse
from ..protocol_choices import ProtocolName, resolve
from ..protocol import Events, Job
from ..raters import RatedSet
from ..sac import SacParams


@dataclass
class RbRLParams:
    """Every offline RbRL setting (the pipeline's fields: `offline.PipelineParams`)."""

    rater: offline.RaterParams = field(default_factory=offline.RaterParams)
    reward: offline.RewardParams = field(default_factory=offline.RewardParams)
    sac: SacParams = field(default_factory=SacParams)
    eval_seed_offset: int = 1000
    """SAC runs on env/agent seed `seed + eval_seed_offset`, unseen by the dataset."""
    protocol: ProtocolName = ""
    """`paper`, `reference` or "": where the paper's text and the reference
    code differ, which every choice not set on its own follows
    (`protocol_choices.py`; "": each at its own default)."""
    k: float = 30.0
    """Sharpness of the class scores Q_i (reference: 30)."""
    empty_class: Literal["zero", "max"] = "zero"
    """Upper boundary of a leading class no label in the batch has: `zero`
    (zero width, from the class shares) or `max` (the RbRL code's
    x_sorted[-1], `reward_model.py:781`)."""


def run(job: Job, events: Events) -> dict:
    params = resolve(parse(RbRLParams, job.params), job.params, "rbrl")

    def sample(rated: RatedSet, batch: int, rng: np.random.Generator):
        pick = rng.choice(len(rated.indices), size=batch * rated.n_classes)
        return rated.indices[pick], torch.from_numpy(rated.classes[pick])

    def loss(pred: torch.Tensor, labels: torch.Tensor, n_classes: int) -> torch.Tensor:
        return rbrl_loss(pred, labels, n_classes, params.k, empty_class=params.empty_class)
    return offline.run(job, events, params, sample, loss)
