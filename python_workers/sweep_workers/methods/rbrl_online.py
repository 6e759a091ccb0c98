"""`rbrl_online`: RbRL (White et al., AAAI 2024) with online ratings, on
the shared SAC (the RbRL code runs on PPO).

The paper runs every online baseline on PEBBLE's SAC "with their default
configurations: a uniform feedback schedule and their respective
trajectory sampling strategies (uncertainty-based …)" (r4-paper.tex:401).
RbRL's code (`Dev1nW/Rating-based-Reinforcement-Learning`, a B-Pref fork)
gives the rest; each choice and its source:

- first query: uniform, later ones by ensemble disagreement (RbRL
  `stable_baselines3/common/on_policy_with_reward_algorithm.py:181-187`,
  walker scripts `--re-feed-type 1`). `selection.first: ""` asks the
  first by disagreement too.
- pre-training: yes, state entropy, then a fresh critic, as PEBBLE (whose
  SAC loop the paper uses) and as RbRL's code (`learn_unsuper`,
  `on_policy_with_reward_algorithm.py:608-617`: state-entropy rollouts,
  then `reset_value()`).
- pool before the first query: 10 episodes — PEBBLE's 1000 seed steps
  plus 9000 pre-training steps of 1000-step episodes (B-Pref scripts
  `num_unsup_steps=9000`). RbRL's own code asks after 32,000 pre-training
  steps on 32 parallel envs (`train_PrefPPO.py:52`, walker scripts
  `--unsuper-step 32000 --n-envs 32`): 32 episodes; `unsupervised_steps:
  31000` gives that.
- reward net: RbRL's, an ensemble of three 3 × 256 LeakyReLU nets with a
  tanh head (`reward_model.py:40,122-123`); R4's Large (1 × 100) is
  `reward_net.architecture: large`.
- training: up to 100 passes (`train_PrefPPO.py:62`), stopping above 97%
  accuracy (`on_policy_with_reward_algorithm.py:204-205`); 100 recent
  episodes kept (`reward_model.py:41`).

Segments are rated by the same simulated rater as R4's, with fixed
classes by default; a query every `schedule.interval` steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from .. import online
from ..feedback import RatingFeedback, SegmentSelection
from ..learners import RatingLearner, TrainParams
from ..params import parse
from ..protocol_choices import resolve
from ..protocol import Events, Job
from ..teachers import RatingTeacher, RatingTeacherParams


@dataclass
class RbRLOnlineParams(online.OnlineParams):
    unsupervised_steps: int = 9000
    """State-entropy pre-training after the seed steps (PEBBLE's 9000; RbRL's
    code 32,000 on 32 envs, i.e. 31000 here for its 32-episode pool)."""
    reset_critic: bool = True
    """A fresh critic after the first reward update (PEBBLE; RbRL's `reset_value()`)."""
    pool: int = 100
    """Recent episodes kept for queries (RbRL `reward_model.py:41`, max_size 100)."""
    reward_net: online.RewardNetParams = field(default_factory=lambda: online.RewardNetParams("bpref", 3, True))
    """RbRL's 3 × 256 ensemble of three with a tanh head (`reward_model.py:40,122-123`)."""
    train: TrainParams = field(default_factory=lambda: TrainParams(epochs=100, stop_accuracy=0.97))
    """RbRL: up to 100 passes, stopping above 97% accuracy."""
    k: float = 30.0
    empty_class: Literal["zero", "max"] = "zero"
    """Upper boundary of a leading class no label in the batch has: `zero`
    (zero width) or `max` (RbRL's code, `reward_model.py:781`)."""
    selection: SegmentSelection = field(default_factory=lambda: SegmentSelection(how="disagreement", first="uniform"))
    teacher: RatingTeacherParams = field(default_factory=RatingTeacherParams)


def run(job: Job, events: Events) -> dict:
    p = resolve(parse(RbRLOnlineParams, job.params), job.params, "rbrl_online")

    def make_feedback(ensemble, in_dim, rng):
        teacher = RatingTeacher(p.teacher)
        learner = RatingLearner(list(ensemble.members), p.train, lambda: teacher.n_classes, p.k, job.seed, p.empty_class)
        return RatingFeedback(learner, teacher, p.selection, p.segment, rng)

    return online.run(job, events, p, make_feedback)
