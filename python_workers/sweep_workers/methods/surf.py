"""`surf`: SURF (Park et al., ICLR 2022): PEBBLE plus semi-supervised
pseudo-labels and temporal cropping.

Each query also draws random unlabelled pairs; in training, unlabelled
pairs the ensemble member already prefers with confidence ≥ τ count with
that preference as label, and every pair is summed over a random crop of
a segment stored `window` steps wider on each side. Defaults: the SURF
README's walker values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .. import online
from ..learners import Crops, PreferenceLearner, SemiSupervised, TrainParams
from ..params import parse
from ..protocol_choices import resolve
from ..protocol import Events, Job
from .pebble import PebbleParams, feedback_for


@dataclass
class SurfParams(PebbleParams):
    train: TrainParams = field(default_factory=lambda: TrainParams(epochs=1000, counting="samples", stop_accuracy=2.0))
    """SURF trains ceil(1000·N/128) steps, with no early stop."""
    threshold: float = 0.99
    """τ: confidence a pseudo-label needs."""
    unlabelled_weight: float = 1.0
    """λ_u."""
    unlabelled_ratio: int = 4
    """μ: unlabelled pairs per labelled pair in a batch."""
    unlabelled_per_label: int = 100
    """Unlabelled pairs drawn per pair asked (SURF's `inv_label_ratio`)."""
    unlabelled_capacity: int = 500_000
    """Newest unlabelled pairs kept (SURF's `capacity` 5e5,
    `reward_model_semi_dataaug.py:22,86-87`; its training script does not
    override it)."""
    window: int = 5
    """Extra steps stored either side of a segment for cropping."""
    crop: int = 5
    """Crops are segment ± crop steps long, one length per pair (`reward_model_semi_dataaug.py:436-447`)."""


def run(job: Job, events: Events) -> dict:
    p = resolve(parse(SurfParams, job.params), job.params, "surf")

    def make_feedback(ensemble, in_dim, rng):
        learner = PreferenceLearner(
            list(ensemble.members),
            p.train,
            p.segment,
            window=p.window,
            crops=Crops(p.segment - p.crop, p.segment + p.crop),
            semi=SemiSupervised(p.threshold, p.unlabelled_weight, p.unlabelled_ratio),
            unlabelled_capacity=p.unlabelled_capacity,
            seed=job.seed,
        )
        return feedback_for(p, learner, rng, unlabelled_per_query=p.unlabelled_per_label * p.schedule.per_query)

    return online.run(job, events, p, make_feedback)
