"""`surf`: SURF (Park et al., ICLR 2022): PEBBLE plus semi-supervised
pseudo-labels and temporal cropping, as SURF's code runs it
(`alinlab/SURF`, `train_PEBBLE_semi_dataaug.py`,
`reward_model_semi_dataaug.py`; "otherwise identical to PEBBLE").

Read in order — the shared parts named here are defined once, elsewhere:

1. SAC, pre-training, schedule and relabelling: PEBBLE's
   (`methods/pebble.py` 1–3 and 7; `online.FeedbackLoop`).
2. Query selection (`Surf.query`): as PEBBLE's (the first uniform, then
   by disagreement), each segment stored `window` steps wider on both
   sides for cropping; every query also draws `unlabelled_per_label` ×
   as many uniform random unlabelled pairs, kept up to
   `unlabelled_capacity` (SURF `inv_label_ratio`, `capacity`).
3. Teacher: B-Pref's scripted teacher on the central window
   (`feedback.ask_preferences`; SURF `r[:, w:-w]`).
4. Loss (`Surf.train`): Bradley–Terry on crops of one length per pair in
   [segment − crop, segment + crop] at independent starts, plus λ_u ×
   the masked mean cross-entropy of unlabelled pairs the member already
   prefers with confidence ≥ τ, μ unlabelled per labelled pair
   (`SurfLearner`: `learners.PreferenceLearner` with `Crops`, plus the
   pseudo-labels; SURF `semi_train_reward`, `get_cropping_mask`), for
   ceil(1000·N/128) steps with no early stop.

Defaults: the SURF README's walker values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch

from .. import online
from ..feedback import ask_preferences, check_pair_selection
from ..learners import Crops, PreferenceLearner, TrainParams
from ..losses import bradley_terry_loss
from ..params import Count, Fraction, NonNegative, Steps, parse
from ..protocol import Events, Job
from ..protocol_choices import ProtocolName, resolve
from ..sac import SacParams
from ..segments import Episode, gather, random_windows, select_pairs
from ..teachers import PreferenceTeacher, PreferenceTeacherParams


@dataclass
class SurfParams:
    """Every SURF setting (what each shared field does: `online.LoopParams`)."""

    sac: SacParams = field(default_factory=SacParams)
    unsupervised_steps: Steps = 9000
    """State-entropy pre-training steps after the seed steps (SURF README `num_unsup_steps`, as PEBBLE)."""
    entropy_k: Count = 5
    reset_critic: bool = True
    """A fresh critic after the first reward update (PEBBLE's, which SURF keeps)."""
    reset_updates: Steps = 100
    segment: Count = 50
    """Steps the teacher judges (SURF `segment` 50)."""
    pool: Count = 100
    schedule: online.ScheduleParams = field(default_factory=online.ScheduleParams)
    """Uniform: a query every 20,000 steps, 10 pairs each, 100 in all (SURF README walker)."""
    reward_net: online.RewardNetParams = field(default_factory=lambda: online.RewardNetParams("bpref", 3, True))
    """B-Pref's three 3 × 256 members with a tanh head, as SURF."""
    hybrid_fraction: Fraction = 0.0
    hybrid_episodes: Count = 10
    normalize_reward: bool = False
    tac_episodes: Steps = 200
    protocol: ProtocolName = ""
    """`paper`, `reference` or "": where the paper's text and the reference
    code differ, which every choice not set on its own follows
    (`protocol_choices.py`; "": each at its own default)."""
    train: TrainParams = field(default_factory=lambda: TrainParams(epochs=1000, counting="samples", stop_accuracy=2.0))
    """SURF trains ceil(1000·N/128) steps, with no early stop (`train_PEBBLE_semi_dataaug.py:162-170`)."""
    selection: Literal["uniform", "disagreement", "entropy"] = "disagreement"
    """`disagreement`, `entropy` or `uniform` (README walker `feed_type` 1)."""
    candidates: Count = 10
    """Random pairs scored per pair asked (B-Pref's `large_batch`)."""
    teacher: PreferenceTeacherParams = field(default_factory=PreferenceTeacherParams)
    threshold: Fraction = 0.99
    """τ: confidence a pseudo-label needs (README walker `threshold_u`)."""
    unlabelled_weight: NonNegative = 1.0
    """λ_u (`lambda_u`)."""
    unlabelled_ratio: Steps = 4
    """μ: unlabelled pairs per labelled pair in a batch (README walker `mu`)."""
    unlabelled_per_label: Steps = 100
    """Unlabelled pairs drawn per pair asked (SURF's `inv_label_ratio`)."""
    unlabelled_capacity: Count = 500_000
    """Newest unlabelled pairs kept (SURF's `capacity` 5e5,
    `reward_model_semi_dataaug.py:22,86-87`; its training script does not
    override it)."""
    window: Steps = 5
    """Extra steps stored either side of a segment for cropping (`dataaug_window`)."""
    crop: Steps = 5
    """Crops are segment ± crop steps long, one length per pair (`reward_model_semi_dataaug.py:436-447`)."""


@dataclass
class SemiSupervised:
    """SURF's pseudo-labels: unlabelled pairs whose predicted preference on
    the central windows is at least `threshold` confident join the loss with
    that preference as label, weighted by `weight`."""

    threshold: float = 0.99
    weight: float = 1.0
    ratio: int = 4
    """Unlabelled pairs per labelled pair in a batch (SURF's μ)."""


class SurfLearner(PreferenceLearner):
    """Bradley–Terry on cropped labelled pairs plus SURF's pseudo-labelled
    unlabelled pairs (`reward_model_semi_dataaug.py`, `semi_train_reward`)."""

    def __init__(
        self,
        members: list,
        p: TrainParams,
        length: int,
        window: int = 0,
        crops: Crops | None = None,
        semi: SemiSupervised | None = None,
        unlabelled_capacity: int = 500_000,
        seed: int = 0,
    ):
        super().__init__(members, p, length, window=window, crops=crops, seed=seed)
        self.semi, self.unlabelled_capacity = semi or SemiSupervised(), unlabelled_capacity
        self.u_first: torch.Tensor | None = None
        self.u_second: torch.Tensor | None = None

    def add_unlabelled(self, first: torch.Tensor, second: torch.Tensor) -> None:
        """Keep the newest `unlabelled_capacity` pairs."""
        if self.u_first is not None:
            first, second = torch.cat([self.u_first, first]), torch.cat([self.u_second, second])
        self.u_first, self.u_second = first[-self.unlabelled_capacity :], second[-self.unlabelled_capacity :]

    def pseudo_labels(self, member, first: torch.Tensor, second: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Confident-enough mask and hard labels, on the uncropped central windows."""
        with torch.no_grad():
            p_first = torch.sigmoid(self._central(member, first) - self._central(member, second))
        confident = torch.maximum(p_first, 1 - p_first) >= self.semi.threshold
        return confident, (p_first >= 0.5).float()

    def _batch_loss(self, member, idx: torch.Tensor) -> tuple[torch.Tensor, int, int]:
        loss, correct, judged = super()._batch_loss(member, idx)
        if self.u_first is None:
            return loss, correct, judged
        u = torch.randint(0, len(self.u_first), (self.semi.ratio * len(idx),), generator=self.rng)
        confident, pseudo = self.pseudo_labels(member, self.u_first[u], self.u_second[u])
        u1, u2 = self._pair_sums(member, self.u_first[u], self.u_second[u])
        confident, pseudo = confident.repeat(len(u1) // len(u)), pseudo.repeat(len(u1) // len(u))
        # As SURF: the mean over the whole unlabelled batch, the
        # unconfident pairs counting zero.
        unlabelled = (bradley_terry_loss(u1, u2, pseudo, reduction="none") * confident).mean()
        return loss + self.semi.weight * unlabelled, correct, judged


class Surf:
    """SURF's feedback: PEBBLE's pairs plus unlabelled ones, and its semi-supervised, cropped loss."""

    def __init__(self, p: SurfParams, members: list, rng: np.random.Generator, seed: int):
        check_pair_selection(p.selection)
        self.p, self.rng = p, rng
        self.learner = SurfLearner(
            members,
            p.train,
            p.segment,
            window=p.window,
            crops=Crops(p.segment - p.crop, p.segment + p.crop),
            semi=SemiSupervised(p.threshold, p.unlabelled_weight, p.unlabelled_ratio),
            unlabelled_capacity=p.unlabelled_capacity,
            seed=seed,
        )
        self.teacher = PreferenceTeacher(p.teacher)
        self.queries = 0

    def query(self, pool: list[Episode], n: int, recent_returns: list[float]) -> dict:
        how = "uniform" if self.queries == 0 else self.p.selection  # as PEBBLE's first query
        self.queries += 1
        learner = self.learner
        pairs = select_pairs(how, pool, learner.members, n, learner.stored, self.rng, self.p.candidates)
        answered = ask_preferences(self.teacher, learner, pool, *pairs, recent_returns, self.rng)
        # SURF's `get_queries(mb_size · inv_label_ratio)`, whatever the selection.
        unlabelled = self.p.unlabelled_per_label * self.p.schedule.per_query
        if unlabelled:
            u1 = random_windows(pool, unlabelled, learner.stored, self.rng)
            u2 = random_windows(pool, unlabelled, learner.stored, self.rng)
            learner.add_unlabelled(gather(pool, u1, learner.stored)[0], gather(pool, u2, learner.stored)[0])
        return {"asked": n, "answered": answered, "selection": how}

    def train(self) -> dict:
        return self.learner.train()


def run(job: Job, events: Events) -> dict:
    p = resolve(parse(SurfParams, job.params), job.params, "surf")
    return online.run(job, events, p, lambda members, rng: Surf(p, members, rng, job.seed))
