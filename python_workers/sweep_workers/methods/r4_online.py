"""`r4_online`: R4 with online ratings (paper, "Design Choices for the
Online Feedback Setting", r4-paper.tex:231-233, and Appendix "Online
Implementation Details"; the R4 code's `train_online.py`).

Read in order — the shared parts named here are defined once, elsewhere:

1. SAC (`sac_backend.py`), rewarded with the mean of the ensemble
   (`online.py`). No pre-training and no critic reset, as the R4 code
   (`--unsupervised_steps 0`).
2. Schedule: dynamic — the waits in `schedule.intervals`, frequent at
   first, then sparser (`online.Schedule`; `configs/online_envs.json`
   `reward_update_every`, r4-paper.tex:232).
3. Query selection (`R4Online.query`): stratified sampling from the 50
   newest episodes — a third of the segments from the top 30% by
   predicted return, each window the highest-predicted one or a random
   one with equal probability (`segments.stratified`, r4-paper.tex:233;
   where the R4 code differs: `selection.stratum`, `window_search`).
4. Teacher: the simulated rater (`teachers.RatingTeacher`). With
   `teacher.end_edges` set, its classes are dynamic — fine edges for the
   first 40 ratings, then merged into coarse ones
   (`train_online.py:133-140, 280-300`), as every online experiment file
   sets them; the default (`end_edges: []`) keeps the start edges fixed.
5. Loss (`R4Online.train`): rMSE — each step draws `train.batch` stacks
   of one rated segment per class, soft-ranks their predicted returns and
   regresses them on the class ranks, plus β·L2; each of three Large
   (1 × 100, tanh) members with a fresh Adam per update, for
   max(1, ⌊max_updates · feedback / budget⌋) steps
   (`RankingLearner`; `losses.rmse_loss`, `raters.stack_columns`).
6. Relabelling of every stored transition (`SacBackend.relabel`,
   `train_online.py:254-278`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from .. import online
from ..feedback import SegmentSelection, ask_ratings
from ..learners import RatedSegments, TrainParams
from ..losses import rmse_loss
from ..params import Count, Fraction, Positive, Steps, parse
from ..protocol import Events, Job
from ..protocol_choices import ProtocolName, resolve
from ..raters import stack_columns
from ..sac import SacParams
from ..segments import Episode
from ..teachers import RatingTeacher, RatingTeacherParams


@dataclass
class R4OnlineParams:
    """Every online R4 setting (what each shared field does: `online.LoopParams`)."""

    sac: SacParams = field(default_factory=SacParams)
    unsupervised_steps: Steps = 0
    """No pre-training (the R4 code's `--unsupervised_steps 0`)."""
    entropy_k: Count = 5
    reset_critic: bool = False
    """No critic reset (the R4 code keeps its SAC)."""
    reset_updates: Steps = 100
    segment: Count = 50
    """Steps per rated segment (the R4 code's `subtrajectory_length` 50)."""
    pool: Count = 50
    """The 50 most recent episodes (r4-paper.tex:233; `deque(maxlen=50)`)."""
    schedule: online.ScheduleParams = field(default_factory=lambda: online.ScheduleParams(kind="dynamic"))
    """Dynamic: queries after waits of 10k, 10k, 20k, 30k, … steps, 10 ratings each, 100 in all (`online_envs.json`)."""
    reward_net: online.RewardNetParams = field(default_factory=online.RewardNetParams)
    """Three Large (1 × 100) members with a tanh head (the R4 code's `ensamble_number=3`, `large`)."""
    hybrid_fraction: Fraction = 0.0
    hybrid_episodes: Count = 10
    normalize_reward: bool = False
    """A loss that fixes r̂ only up to scale (rMSE: about one unit of
    segment return per class) can leave its per-step spread small against
    SAC's entropy bonus in a short run; `true` divides SAC's reward by its
    standard deviation over the buffer after each update, which changes no
    ranking, preference or optimal policy. The R4 code uses the raw r̂."""
    tac_episodes: Steps = 200
    protocol: ProtocolName = ""
    """`paper`, `reference` or "": where the paper's text and the reference
    code differ, which every choice not set on its own follows
    (`protocol_choices.py`; "": each at its own default)."""
    train: TrainParams = field(
        default_factory=lambda: TrainParams(batch=64, l2=0.01, l2_form="returns", fresh_optimizer=True)
    )
    """`batch`: stacks per step (the paper's B = 64; the R4 code uses 10);
    β = 0.01 (`reward_l2_lambda`, walker); a new Adam per update."""
    max_updates: Count = 1000
    """Gradient steps of an update once the whole budget is held (the paper's
    "Reward Updates"); fewer before, in proportion to the feedback held."""
    strength: Positive = 1.0
    """Soft-rank regularization strength ε."""
    selection: SegmentSelection = field(default_factory=SegmentSelection)
    teacher: RatingTeacherParams = field(default_factory=RatingTeacherParams)


class RankingLearner(RatedSegments):
    """R4: each step draws `batch` stacks of one rated segment per class
    present, soft-ranks the stack's predicted returns and regresses them on
    the ranks of the classes (rMSE). An update takes
    max(1, ⌊max_steps · feedback / budget⌋) steps, growing with the feedback
    held, as the R4 reference does (`train_online.py`, `num_generations`)."""

    def __init__(self, members, p: TrainParams, max_steps: int, budget: int, strength: float = 1.0, seed: int = 0):
        super().__init__(members, p, seed)
        self.max_steps, self.budget, self.strength = max_steps, budget, strength

    def stacks(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(batch, K) indices of segments, one per present class per row,
        drawn with replacement within each class; and the (batch, K) classes."""
        present = torch.unique(self.classes)
        groups = [torch.nonzero(self.classes == c).squeeze(1) for c in present]
        columns = stack_columns(groups, batch, lambda g, n: g[torch.randint(0, len(g), (n,), generator=self.rng)])
        return torch.stack(columns, 1), present.float().repeat(batch, 1)

    def train(self) -> dict:
        self._begin()
        if len(torch.unique(self.classes)) < 2:
            return {"loss": None, "gradient_steps": 0, "labelled": len(self)}
        steps = max(1, int(self.max_steps * len(self) / self.budget))
        loss = torch.zeros(())
        for _ in range(steps):
            loss = torch.zeros(())
            for member in self.members:
                idx, classes = self.stacks(self.p.batch)
                pred = member(self.segments[idx.reshape(-1)]).sum(-1).reshape(idx.shape)
                loss = loss + rmse_loss(pred, classes, self.strength) + self._l2(member, pred)
            self._step(loss)
        return {"loss": float(loss.detach()), "gradient_steps": steps, "labelled": len(self)}


class R4Online:
    """R4's feedback: stratified segments, rated, learned with rMSE."""

    def __init__(self, p: R4OnlineParams, members: list, rng: np.random.Generator, seed: int):
        p.selection.check()
        self.p, self.rng = p, rng
        self.learner = RankingLearner(members, p.train, p.max_updates, p.schedule.budget, p.strength, seed)
        self.teacher = RatingTeacher(p.teacher)
        self.queries = 0

    def query(self, pool: list[Episode], n: int, recent_returns: list[float]) -> dict:
        windows, how = self.p.selection.choose(self.queries, pool, self.learner.members, n, self.p.segment, self.rng)
        self.queries += 1
        answered = ask_ratings(self.teacher, self.learner, pool, windows, self.p.segment)
        return {"asked": n, "answered": answered, "classes": self.teacher.n_classes, "selection": how}

    def train(self) -> dict:
        return self.learner.train()


def run(job: Job, events: Events) -> dict:
    p = resolve(parse(R4OnlineParams, job.params), job.params, "r4_online")
    return online.run(job, events, p, lambda members, rng: R4Online(p, members, rng, job.seed))
