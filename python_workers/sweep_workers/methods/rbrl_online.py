"""`rbrl_online`: RbRL (White et al., AAAI 2024) with online ratings, on
the shared SAC (the RbRL code runs on PPO).

Segments chosen by ensemble disagreement, rated by the same simulated
rater as R4, the same ensemble of three Large (tanh) models trained with
the rating cross-entropy, and a query every `schedule.interval` steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .. import online
from ..feedback import RatingFeedback, SegmentSelection
from ..learners import RatingLearner, TrainParams
from ..params import parse
from ..protocol import Events, Job
from ..teachers import RatingTeacher, RatingTeacherParams


@dataclass
class RbRLOnlineParams(online.OnlineParams):
    train: TrainParams = field(default_factory=lambda: TrainParams(epochs=100, stop_accuracy=0.97))
    """RbRL: up to 100 passes, stopping above 97% accuracy."""
    k: float = 30.0
    selection: SegmentSelection = field(default_factory=lambda: SegmentSelection(how="disagreement"))
    teacher: RatingTeacherParams = field(default_factory=RatingTeacherParams)


def run(job: Job, events: Events) -> dict:
    p = parse(RbRLOnlineParams, job.params)

    def make_feedback(ensemble, in_dim, rng):
        teacher = RatingTeacher(p.teacher)
        learner = RatingLearner(list(ensemble.members), p.train, lambda: teacher.n_classes, p.k, job.seed)
        return RatingFeedback(learner, teacher, p.selection, p.segment, rng)

    return online.run(job, events, p, make_feedback)
