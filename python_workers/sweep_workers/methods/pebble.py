"""`pebble`: PEBBLE (Lee et al., ICML 2021) on the shared online loop.

Unsupervised pre-training on the state-entropy reward, then pairs of
segments chosen by ensemble disagreement (the first query uniformly),
labelled by B-Pref's scripted teacher, a Bradley–Terry ensemble of three
3 × 256 networks, a fresh critic after the first reward update, and a
query every `schedule.interval` steps. Defaults: B-Pref's DMC scripts.
"""

from __future__ import annotations

from typing import Literal

from dataclasses import dataclass, field

from .. import online
from ..feedback import PreferenceFeedback
from ..learners import PreferenceLearner, TrainParams
from ..params import parse
from ..protocol_choices import resolve
from ..protocol import Events, Job
from ..teachers import PreferenceTeacher, PreferenceTeacherParams


@dataclass
class PebbleParams(online.OnlineParams):
    unsupervised_steps: int = 9000
    reset_critic: bool = True
    pool: int = 100
    reward_net: online.RewardNetParams = field(default_factory=lambda: online.RewardNetParams("bpref", 3, True))
    train: TrainParams = field(default_factory=lambda: TrainParams(epochs=50, stop_accuracy=0.97))
    selection: Literal["uniform", "disagreement", "entropy"] = "disagreement"
    """`disagreement`, `entropy` or `uniform`."""
    candidates: int = 10
    """Random pairs scored per pair asked (B-Pref's `large_batch`)."""
    teacher: PreferenceTeacherParams = field(default_factory=PreferenceTeacherParams)


def feedback_for(p: PebbleParams, learner: PreferenceLearner, rng, **kwargs) -> PreferenceFeedback:
    return PreferenceFeedback(learner, PreferenceTeacher(p.teacher), p.selection, rng, p.candidates, **kwargs)


def run(job: Job, events: Events) -> dict:
    p = resolve(parse(PebbleParams, job.params), job.params, "pebble")

    def make_feedback(ensemble, in_dim, rng):
        learner = PreferenceLearner(list(ensemble.members), p.train, p.segment, seed=job.seed)
        return feedback_for(p, learner, rng)

    return online.run(job, events, p, make_feedback)
