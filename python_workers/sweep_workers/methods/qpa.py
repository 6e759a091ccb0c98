"""`qpa`: Query-Policy Alignment (Hu et al., ICLR 2024) on the shared loop.

Policy-aligned queries: both segments of a pair come from the newest
`recent_episodes` episodes, so the teacher judges what the current policy
does; hybrid experience replay: half of each SAC batch from the newest
transitions, from the first reward update (after pre-training) until the
budget is spent (`train_QPA.py:229-262`); and temporal-crop augmentation:
each labelled pair drawn counts as 20 crops, both sides of a crop of one
length. One reward network, as QPA's scripts use.
"""

from __future__ import annotations

from typing import Literal

from dataclasses import dataclass, field

from .. import online
from ..learners import Crops, PreferenceLearner, TrainParams
from ..params import parse
from ..protocol_choices import resolve
from ..protocol import Events, Job
from .pebble import PebbleParams, feedback_for


@dataclass
class QpaParams(PebbleParams):
    unsupervised_steps: int = 9000
    """State-entropy pre-training steps after the seed steps (QPA
    `config/train_QPA.yaml` num_unsup_steps: 9000, as PEBBLE)."""
    reset_critic: bool = True
    """A fresh critic after the first reward update (QPA `train_QPA.py:218-224`)."""
    reward_net: online.RewardNetParams = field(default_factory=lambda: online.RewardNetParams("bpref", 1, True))
    train: TrainParams = field(
        default_factory=lambda: TrainParams(epochs=2000, counting="samples", stop_accuracy=0.98, stop_rule="cumulative")
    )
    """ceil(2000·N/128) steps (QPA `train_QPA.py:143`, reward_update 2000),
    stopping once the update's accuracy so far is ≥ 0.98 (`reward_model.py:761`)."""
    selection: Literal["uniform", "disagreement", "entropy"] = "uniform"
    recent_episodes: int = 10
    """Queries come from this many newest episodes (QPA's `max_reward_buffer_size`)."""
    hybrid_fraction: float = 0.5
    hybrid_episodes: int = 10
    crop_min: int = 35
    crop_max: int = 45
    """Crop lengths (QPA: segment − 15 to segment − 5, `reward_model.py:684`)."""
    crop_copies: int = 20
    """Crops per labelled pair in each batch (QPA `data_aug_ratio` 20, `config/train_QPA.yaml`)."""


def run(job: Job, events: Events) -> dict:
    p = resolve(parse(QpaParams, job.params), job.params, "qpa")

    def make_feedback(ensemble, in_dim, rng):
        learner = PreferenceLearner(
            list(ensemble.members), p.train, p.segment, crops=Crops(p.crop_min, p.crop_max, p.crop_copies), seed=job.seed
        )
        return feedback_for(p, learner, rng, newest=p.recent_episodes)

    return online.run(job, events, p, make_feedback)
