"""`pebble`: PEBBLE (Lee et al., ICML 2021), as B-Pref's code runs it
(`rll-research/BPref` @ f3ece2e, `train_PEBBLE.py`; the paper runs every
online baseline on PEBBLE's SAC, r4-paper.tex:401, 1453-1474).

Read in order — the shared parts named here are defined once, elsewhere:

1. SAC (`sac_backend.py`): the paper's PEBBLE SAC table sets `sac`'s
   values in the experiment files; SAC is rewarded with the mean of the
   reward ensemble (`online.py`).
2. Pre-training: after the `sac.learning_starts` seed steps,
   `unsupervised_steps` steps learn on the state-entropy reward
   (`replay.StateEntropy`; B-Pref `agent/sac.py`, `num_unsup_steps` 9000
   in its DMC scripts).
3. Schedule: the first query right after pre-training, then one every
   `schedule.interval` steps (B-Pref `num_interact`), `schedule.per_query`
   pairs each, until `schedule.budget` pairs were asked (`online.Schedule`;
   skipped pairs count, as B-Pref's `total_feedback`).
4. Query selection (`Pebble.query`): pairs of `segment`-step windows of
   the `pool` newest episodes; the first query uniform, later ones the
   most informative of `candidates` × as many random pairs by ensemble
   `disagreement` (B-Pref `feed_type` 1) or `entropy` (2)
   (`segments.select_pairs`; B-Pref `train_PEBBLE.py:127-166`).
5. Teacher: B-Pref's scripted teacher (`teachers.PreferenceTeacher`;
   `reward_model.py:371-422`), oracle by default.
6. Loss (`Pebble.train`): Bradley–Terry cross-entropy, each of three
   3 × 256 LeakyReLU/tanh members on its own shuffle, up to `train.epochs`
   passes, stopping above 97% accuracy (`learners.PreferenceLearner`;
   B-Pref `reward_model.py:601-656`, DMC scripts `reward_update` 50).
7. Relabelling: every stored transition gets the new r̂
   (`SacBackend.relabel`; B-Pref `relabel_with_predictor`); after the
   first reward update pre-training ends and the critic is reset, then
   `reset_updates` SAC updates (B-Pref `train_PEBBLE.py` step 3,
   `reset_update` 100) (`online.FeedbackLoop`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .. import online
from ..feedback import ask_preferences, check_pair_selection
from ..learners import PreferenceLearner, TrainParams
from ..params import Count, Fraction, Steps, parse
from ..protocol import Events, Job
from ..protocol_choices import ProtocolName, resolve
from ..sac import SacParams
from ..segments import Episode, select_pairs
from ..teachers import PreferenceTeacher, PreferenceTeacherParams


@dataclass
class PebbleParams:
    """Every PEBBLE setting (what each shared field does: `online.LoopParams`);
    the defaults are B-Pref's DMC scripts'."""

    sac: SacParams = field(default_factory=SacParams)
    unsupervised_steps: Steps = 9000
    """State-entropy pre-training steps after the seed steps (B-Pref scripts `num_unsup_steps`)."""
    entropy_k: Count = 5
    """k of the state entropy (B-Pref `topK` 5)."""
    reset_critic: bool = True
    """A fresh critic after the first reward update (B-Pref `agent.reset_critic()`)."""
    reset_updates: Steps = 100
    """SAC updates right after the reset (B-Pref `reset_update` 100)."""
    segment: Count = 50
    """Steps per segment (B-Pref `segment` 50)."""
    pool: Count = 100
    """Recent episodes queries come from (B-Pref `max_size` 100)."""
    schedule: online.ScheduleParams = field(default_factory=online.ScheduleParams)
    """Uniform: a query every 20,000 steps (B-Pref walker `num_interact`), 10 pairs each, 100 in all (the SURF README's PEBBLE run)."""
    reward_net: online.RewardNetParams = field(default_factory=lambda: online.RewardNetParams("bpref", 3, True))
    """Three 3 × 256 LeakyReLU members with a tanh head (B-Pref `gen_net`, `ensemble_size` 3)."""
    hybrid_fraction: Fraction = 0.0
    """QPA's hybrid replay; PEBBLE samples uniformly."""
    hybrid_episodes: Count = 10
    normalize_reward: bool = False
    """B-Pref rewards SAC with the raw r̂."""
    tac_episodes: Steps = 200
    protocol: ProtocolName = ""
    """`paper`, `reference` or "": where the paper's text and the reference
    code differ, which every choice not set on its own follows
    (`protocol_choices.py`; "": each at its own default)."""
    train: TrainParams = field(default_factory=lambda: TrainParams(epochs=50, stop_accuracy=0.97))
    """Up to 50 passes over the labels, stopping once a pass is above 97% accurate (B-Pref `learn_reward`)."""
    selection: Literal["uniform", "disagreement", "entropy"] = "disagreement"
    """`disagreement`, `entropy` or `uniform` (B-Pref `feed_type` 1, 2, 0)."""
    candidates: Count = 10
    """Random pairs scored per pair asked (B-Pref's `large_batch`)."""
    teacher: PreferenceTeacherParams = field(default_factory=PreferenceTeacherParams)


class Pebble:
    """PEBBLE's feedback: which pairs it asks about and how it learns from them."""

    def __init__(self, p: PebbleParams, members: list, rng: np.random.Generator, seed: int):
        check_pair_selection(p.selection)
        self.p, self.rng = p, rng
        self.learner = PreferenceLearner(members, p.train, p.segment, seed=seed)
        self.teacher = PreferenceTeacher(p.teacher)
        self.queries = 0

    def query(self, pool: list[Episode], n: int, recent_returns: list[float]) -> dict:
        # B-Pref's first query is uniform whatever the selection: an
        # untrained ensemble's disagreement means nothing yet.
        how = "uniform" if self.queries == 0 else self.p.selection
        self.queries += 1
        learner = self.learner
        pairs = select_pairs(how, pool, learner.members, n, learner.stored, self.rng, self.p.candidates)
        answered = ask_preferences(self.teacher, learner, pool, *pairs, recent_returns, self.rng)
        return {"asked": n, "answered": answered, "selection": how}

    def train(self) -> dict:
        return self.learner.train()


def run(job: Job, events: Events) -> dict:
    p = resolve(parse(PebbleParams, job.params), job.params, "pebble")
    return online.run(job, events, p, lambda members, rng: Pebble(p, members, rng, job.seed))
