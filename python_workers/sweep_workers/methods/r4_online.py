"""`r4_online`: R4 with online ratings (paper, "Design Choices for the
Online Feedback Setting" and Appendix "Online Implementation Details").

Segments chosen by stratified sampling from the 50 newest episodes, rated
by a simulated rater with dynamic classes, an ensemble of three Large
(1 × 100, tanh) models trained with the rMSE loss, and the dynamic
feedback schedule. No pre-training and no critic reset, as the R4 code.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .. import online
from ..feedback import RatingFeedback, SegmentSelection
from ..learners import RankingLearner, TrainParams
from ..params import parse
from ..protocol_choices import resolve
from ..protocol import Events, Job
from ..teachers import RatingTeacher, RatingTeacherParams


@dataclass
class R4OnlineParams(online.OnlineParams):
    pool: int = 50
    schedule: online.ScheduleParams = field(default_factory=lambda: online.ScheduleParams(kind="dynamic"))
    train: TrainParams = field(
        default_factory=lambda: TrainParams(batch=64, l2=0.01, l2_form="returns", fresh_optimizer=True)
    )
    """`batch`: stacks per step (the paper's B = 64; the R4 code uses 10)."""
    max_updates: int = 1000
    """Gradient steps of an update once the whole budget is held (the paper's
    "Reward Updates"); fewer before, in proportion to the feedback held."""
    strength: float = 1.0
    """Soft-rank regularization strength ε."""
    selection: SegmentSelection = field(default_factory=SegmentSelection)
    teacher: RatingTeacherParams = field(default_factory=RatingTeacherParams)


def run(job: Job, events: Events) -> dict:
    p = resolve(parse(R4OnlineParams, job.params), job.params, "r4_online")

    def make_feedback(ensemble, in_dim, rng):
        learner = RankingLearner(list(ensemble.members), p.train, p.max_updates, p.schedule.budget, p.strength, job.seed)
        return RatingFeedback(learner, RatingTeacher(p.teacher), p.selection, p.segment, rng)

    return online.run(job, events, p, make_feedback)
