"""`qpa`: Query-Policy Alignment (Hu et al., ICLR 2024) on the shared loop.

Policy-aligned queries: both segments of a pair come from the newest
`recent_episodes` episodes, so the teacher judges what the current policy
does; hybrid experience replay: half of each SAC batch from the newest
transitions while feedback is collected; and temporal-crop augmentation of
every labelled pair. One reward network, as QPA's scripts use.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .. import online
from ..learners import Crops, PreferenceLearner, TrainParams
from ..params import parse
from ..protocol import Events, Job
from .pebble import PebbleParams, feedback_for


@dataclass
class QpaParams(PebbleParams):
    reward_net: online.RewardNetParams = field(default_factory=lambda: online.RewardNetParams("bpref", 1, True))
    train: TrainParams = field(default_factory=lambda: TrainParams(epochs=2000, counting="samples", stop_accuracy=0.98))
    selection: str = "uniform"
    recent_episodes: int = 10
    """Queries come from this many newest episodes (QPA's `max_reward_buffer_size`)."""
    hybrid_fraction: float = 0.5
    hybrid_episodes: int = 10
    crop_min: int = 35
    crop_max: int = 45
    """Crop lengths (QPA: segment − 15 to segment − 5)."""


def run(job: Job, events: Events) -> dict:
    p = parse(QpaParams, job.params)

    def make_feedback(ensemble, in_dim, rng):
        learner = PreferenceLearner(
            list(ensemble.members), p.train, p.segment, crops=Crops(p.crop_min, p.crop_max), seed=job.seed
        )
        return feedback_for(p, learner, rng, newest=p.recent_episodes)

    return online.run(job, events, p, make_feedback)
