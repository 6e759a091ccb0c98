"""`qpa`: Query-Policy Alignment (Hu et al., ICLR 2024), as QPA's code runs
it (`huxiao09/QPA` @ 7e9e49e, `train_QPA.py`, `reward_model.py`,
`config/train_QPA.yaml`, `run_QPA.sh`; a fork of B-Pref).

Read in order — the shared parts named here are defined once, elsewhere:

1. SAC, pre-training and relabelling: PEBBLE's (`methods/pebble.py`;
   QPA `num_unsup_steps` 9000, `reset_update` 100).
2. Schedule: a query every `schedule.interval` steps after pre-training
   (`online.Schedule`; `run_QPA.sh` walker: 20000, 10 pairs, 100 in all).
3. Hybrid experience replay: from the first reward update (after
   pre-training and the reset's updates) until the budget is spent, half
   of each SAC batch from the newest `hybrid_episodes` episodes
   (`SacBackend.hybrid_replay`; `train_QPA.py:195-262`, `her_ratio` 0.5).
4. Query selection (`Qpa.query`): policy-aligned — both segments of a
   pair uniform from the newest `recent_episodes` episodes, so the teacher
   judges what the current policy does (QPA `max_reward_buffer_size` 10,
   `explore=false`).
5. Teacher: B-Pref's scripted teacher (`feedback.ask_preferences`).
6. Loss (`Qpa.train`): Bradley–Terry on 20 crops per labelled pair, both
   sides of a crop of one length in [segment − 15, segment − 5] at
   independent starts, for ceil(2000·N/128) steps, stopping once the
   update's accuracy so far is ≥ 0.98 (`learners.PreferenceLearner` with
   `Crops`; `reward_model.py:680-761`). One reward network
   (`ensemble_size=1`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .. import online
from ..feedback import ask_preferences, check_pair_selection
from ..learners import Crops, PreferenceLearner, TrainParams
from ..params import Count, Fraction, Steps, parse
from ..protocol import Events, Job
from ..protocol_choices import ProtocolName, resolve
from ..sac import SacParams
from ..segments import Episode, select_pairs
from ..teachers import PreferenceTeacher, PreferenceTeacherParams


@dataclass
class QpaParams:
    """Every QPA setting (what each shared field does: `online.LoopParams`)."""

    sac: SacParams = field(default_factory=SacParams)
    unsupervised_steps: Steps = 9000
    """State-entropy pre-training steps after the seed steps (QPA
    `config/train_QPA.yaml` num_unsup_steps: 9000, as PEBBLE)."""
    entropy_k: Count = 5
    """k of the state entropy (QPA `topK` 5)."""
    reset_critic: bool = True
    """A fresh critic after the first reward update (QPA `train_QPA.py:218-224`)."""
    reset_updates: Steps = 100
    """SAC updates right after the reset (QPA `reset_update` 100)."""
    segment: Count = 50
    """Steps per segment (QPA `segment` 50)."""
    pool: Count = 100
    """Recent episodes kept; queries use only the newest `recent_episodes` of them."""
    schedule: online.ScheduleParams = field(default_factory=online.ScheduleParams)
    """Uniform: a query every 20,000 steps, 10 pairs each, 100 in all (`run_QPA.sh` walker_walk)."""
    reward_net: online.RewardNetParams = field(default_factory=lambda: online.RewardNetParams("bpref", 1, True))
    """One 3 × 256 LeakyReLU network with a tanh head (QPA `ensemble_size=1`)."""
    hybrid_fraction: Fraction = 0.5
    """Share of each SAC batch from the newest transitions (QPA `her_ratio` 0.5)."""
    hybrid_episodes: Count = 10
    """Episodes the newest transitions span (QPA `max_reward_buffer_size` 10)."""
    normalize_reward: bool = False
    """QPA rewards SAC with the raw r̂."""
    tac_episodes: Steps = 200
    protocol: ProtocolName = ""
    """`paper`, `reference` or "": where the paper's text and the reference
    code differ, which every choice not set on its own follows
    (`protocol_choices.py`; "": each at its own default)."""
    train: TrainParams = field(
        default_factory=lambda: TrainParams(epochs=2000, counting="samples", stop_accuracy=0.98, stop_rule="cumulative")
    )
    """ceil(2000·N/128) steps (QPA `train_QPA.py:143`, reward_update 2000),
    stopping once the update's accuracy so far is ≥ 0.98 (`reward_model.py:761`)."""
    selection: Literal["uniform", "disagreement", "entropy"] = "uniform"
    """Uniform over the newest episodes (QPA `uniform_sampling`)."""
    candidates: Count = 10
    """Random pairs scored per pair asked, where `selection` scores them."""
    teacher: PreferenceTeacherParams = field(default_factory=PreferenceTeacherParams)
    recent_episodes: Count = 10
    """Queries come from this many newest episodes (QPA's `max_reward_buffer_size`)."""
    crop_min: Count = 35
    crop_max: Count = 45
    """Crop lengths (QPA: segment − 15 to segment − 5, `reward_model.py:684`)."""
    crop_copies: Count = 20
    """Crops per labelled pair in each batch (QPA `data_aug_ratio` 20, `config/train_QPA.yaml`)."""


class Qpa:
    """QPA's feedback: policy-aligned pairs and its cropped loss."""

    def __init__(self, p: QpaParams, members: list, rng: np.random.Generator, seed: int):
        check_pair_selection(p.selection)
        self.p, self.rng = p, rng
        self.learner = PreferenceLearner(members, p.train, p.segment, crops=Crops(p.crop_min, p.crop_max, p.crop_copies), seed=seed)
        self.teacher = PreferenceTeacher(p.teacher)
        self.queries = 0

    def query(self, pool: list[Episode], n: int, recent_returns: list[float]) -> dict:
        how = "uniform" if self.queries == 0 else self.p.selection
        self.queries += 1
        learner = self.learner
        pairs = select_pairs(how, pool, learner.members, n, learner.stored, self.rng, self.p.candidates, self.p.recent_episodes)
        answered = ask_preferences(self.teacher, learner, pool, *pairs, recent_returns, self.rng)
        return {"asked": n, "answered": answered, "selection": how}

    def train(self) -> dict:
        return self.learner.train()


def run(job: Job, events: Events) -> dict:
    p = resolve(parse(QpaParams, job.params), job.params, "qpa")
    return online.run(job, events, p, lambda members, rng: Qpa(p, members, rng, job.seed))
