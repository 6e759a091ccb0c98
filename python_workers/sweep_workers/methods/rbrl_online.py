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

Read in order — the shared parts named here are defined once, elsewhere:
SAC, pre-training, schedule and relabelling as PEBBLE's
(`methods/pebble.py`; `online.FeedbackLoop`); query selection
(`RbRLOnline.query`, `feedback.SegmentSelection`); the teacher, R4's
simulated rater with fixed classes by default (`teachers.RatingTeacher`);
the loss (`RbRLOnline.train`), RbRL's rating cross-entropy with class
boundaries from the batch's label counts (`RatingLearner`,
`losses.rbrl_scores`); a query every `schedule.interval` steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch

from .. import online
from ..feedback import SegmentSelection, ask_ratings
from ..learners import RatedSegments, TrainParams
from ..losses import rbrl_scores
from ..params import Count, Fraction, Steps, parse
from ..protocol import Events, Job
from ..protocol_choices import ProtocolName, resolve
from ..sac import SacParams
from ..segments import Episode
from ..teachers import RatingTeacher, RatingTeacherParams


@dataclass
class RbRLOnlineParams:
    """Every online RbRL setting (what each shared field does: `online.LoopParams`)."""

    sac: SacParams = field(default_factory=SacParams)
    unsupervised_steps: Steps = 9000
    """State-entropy pre-training after the seed steps (PEBBLE's 9000; RbRL's
    code 32,000 on 32 envs, i.e. 31000 here for its 32-episode pool)."""
    entropy_k: Count = 5
    reset_critic: bool = True
    """A fresh critic after the first reward update (PEBBLE; RbRL's `reset_value()`)."""
    reset_updates: Steps = 100
    segment: Count = 50
    pool: Count = 100
    """Recent episodes kept for queries (RbRL `reward_model.py:41`, max_size 100)."""
    schedule: online.ScheduleParams = field(default_factory=online.ScheduleParams)
    """Uniform, as the paper runs every baseline (r4-paper.tex:401)."""
    reward_net: online.RewardNetParams = field(default_factory=lambda: online.RewardNetParams("bpref", 3, True))
    """RbRL's 3 × 256 ensemble of three with a tanh head (`reward_model.py:40,122-123`)."""
    hybrid_fraction: Fraction = 0.0
    hybrid_episodes: Count = 10
    normalize_reward: bool = False
    tac_episodes: Steps = 200
    protocol: ProtocolName = ""
    """`paper`, `reference` or "": where the paper's text and the reference
    code differ, which every choice not set on its own follows
    (`protocol_choices.py`; "": each at its own default)."""
    train: TrainParams = field(default_factory=lambda: TrainParams(epochs=100, stop_accuracy=0.97))
    """RbRL: up to 100 passes, stopping above 97% accuracy."""
    k: float = 30.0
    """Sharpness of the class scores Q_i (RbRL's code: 30)."""
    empty_class: Literal["zero", "max"] = "zero"
    """Upper boundary of a leading class no label in the batch has: `zero`
    (zero width) or `max` (RbRL's code, `reward_model.py:781`)."""
    selection: SegmentSelection = field(default_factory=lambda: SegmentSelection(how="disagreement", first="uniform"))
    teacher: RatingTeacherParams = field(default_factory=RatingTeacherParams)


class RatingLearner(RatedSegments):
    """RbRL's rating cross-entropy on batches of rated segments (RbRL
    `reward_model.py`, `train_reward`): class scores of the batch's
    min-max normalised predicted returns against boundaries from its label
    counts (`losses.rbrl_scores`)."""

    def __init__(self, members, p: TrainParams, n_classes_fn, k: float = 30.0, seed: int = 0, empty_class: str = "zero"):
        super().__init__(members, p, seed)
        self.n_classes_fn = n_classes_fn
        self.k, self.empty_class = k, empty_class

    def train(self) -> dict:
        n_classes = self.n_classes_fn()

        def batch_loss(member, idx: torch.Tensor) -> tuple[torch.Tensor, int, int]:
            pred = member(self.segments[idx]).sum(-1)
            labels = self.classes[idx]
            q = rbrl_scores(pred, labels, n_classes, self.k, empty_class=self.empty_class)
            loss = torch.nn.functional.cross_entropy(q, labels) + self._l2(member, pred)
            return loss, int((q.argmax(1) == labels).sum()), len(idx)

        return self._epochs(len(self), batch_loss)


class RbRLOnline:
    """RbRL's feedback: segments by disagreement (the first uniformly), rated, learned with the rating cross-entropy."""

    def __init__(self, p: RbRLOnlineParams, members: list, rng: np.random.Generator, seed: int):
        p.selection.check()
        self.p, self.rng = p, rng
        self.teacher = RatingTeacher(p.teacher)
        self.learner = RatingLearner(members, p.train, self._classes, p.k, seed, p.empty_class)
        self.queries = 0

    def query(self, pool: list[Episode], n: int, recent_returns: list[float]) -> dict:
        windows, how = self.p.selection.choose(self.queries, pool, self.learner.members, n, self.p.segment, self.rng)
        self.queries += 1
        answered = ask_ratings(self.teacher, self.learner, pool, windows, self.p.segment)
        return {"asked": n, "answered": answered, "classes": self.teacher.n_classes, "selection": how}

    def train(self) -> dict:
        return self.learner.train()

    def _classes(self) -> int:
        """The teacher's classes at training time (they grow and merge); a
        method, not a lambda, so that a checkpoint pickles it."""
        return self.teacher.n_classes


def run(job: Job, events: Events) -> dict:
    p = resolve(parse(RbRLOnlineParams, job.params), job.params, "rbrl_online")
    return online.run(job, events, p, lambda members, rng: RbRLOnline(p, members, rng, job.seed))
