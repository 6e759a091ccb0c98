"""What the online methods' reward learners share: they hold the labelled
segments gathered so far and train the reward ensemble on them after each
query.

- `RewardLearner`: the training loop every learner runs — minibatch
  steps, each member on its own shuffle, counted and stopped as
  `TrainParams` says, one Adam (kept or fresh per update), the L2 term.
- `PreferenceLearner`: Bradley–Terry on pairs of segments (PEBBLE, QPA),
  optionally on temporal `Crops` (QPA; SURF, whose pseudo-labels
  `methods/surf.py` adds).
- `RatedSegments`: rated segments (R4, RbRL), whose losses are in
  `methods/r4_online.py` and `methods/rbrl_online.py`.

Every member is trained on batches of its own, as if alone; their mean is
the reward the agent sees.
"""

from __future__ import annotations

from typing import Literal

import math
from dataclasses import dataclass

import numpy as np
import torch

from .losses import bradley_terry_loss, l2_penalty
from .params import Count, NonNegative, Positive


@dataclass
class TrainParams:
    """How each reward update trains."""

    learning_rate: Positive = 3e-4
    batch: Count = 128
    """Labelled items (pairs, rated segments or R4 stacks) per gradient step."""
    epochs: NonNegative = 50.0
    """Epochs per update (B-Pref's `reward_update`), counted as `counting` says."""
    counting: Literal["passes", "samples"] = "passes"
    """`passes`: epochs × ceil(N/batch) steps, a pass over all N labels
    each (B-Pref, RbRL); `samples`: ceil(epochs·N/batch) steps, epochs × N
    labels drawn in all (SURF, QPA). With fewer labels than a batch, a
    pass is one step, so the two differ by a factor of batch/N."""
    stop_accuracy: NonNegative = 0.97
    """Stop an update once the training accuracy `stop_rule` names reaches this (B-Pref: 0.97; > 1 never)."""
    stop_rule: Literal["pass", "cumulative"] = "pass"
    """`pass`: after each pass over the labels, stop if that pass's accuracy
    exceeds `stop_accuracy` (B-Pref `train_PEBBLE.py` learn_reward, RbRL
    `on_policy_with_reward_algorithm.py:204-205`); `cumulative`: after each
    step, stop if the accuracy over every batch of this update so far is at
    least `stop_accuracy` (QPA `reward_model.py:761`)."""
    l2: NonNegative = 0.0
    """β of the L2 term."""
    l2_form: Literal["returns", "params"] = "returns"
    """`returns`: β·mean(R̂²) (the paper); `params`: β·Σ‖θ‖ (the reference code); `losses.l2_penalty`."""
    fresh_optimizer: bool = False
    """A new Adam at every update (the R4 reference) instead of one kept across updates (B-Pref)."""


class RewardLearner:
    def __init__(self, members: list[torch.nn.Module], p: TrainParams):
        if p.l2_form not in ("returns", "params"):
            raise ValueError(f"l2_form: {p.l2_form!r}; use returns or params")
        if p.counting not in ("passes", "samples"):
            raise ValueError(f"counting: {p.counting!r}; use passes or samples")
        if p.stop_rule not in ("pass", "cumulative"):
            raise ValueError(f"stop_rule: {p.stop_rule!r}; use pass or cumulative")
        self.members = members
        self.p = p
        self.optimizer = self._new_optimizer()

    def _new_optimizer(self) -> torch.optim.Optimizer:
        params = [w for m in self.members for w in m.parameters()]
        return torch.optim.Adam(params, lr=self.p.learning_rate)

    def _l2(self, member: torch.nn.Module, pred: torch.Tensor) -> torch.Tensor:
        return l2_penalty(member, pred, self.p.l2, self.p.l2_form) if self.p.l2 else torch.zeros(())

    def _step(self, loss: torch.Tensor) -> None:
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()

    def _begin(self) -> None:
        if self.p.fresh_optimizer:
            self.optimizer = self._new_optimizer()

    def _steps(self, n: int) -> int:
        if self.p.counting == "passes":
            return int(math.ceil(self.p.epochs) * math.ceil(n / self.p.batch))
        return math.ceil(self.p.epochs * n / self.p.batch)

    def _epochs(self, n: int, batch_loss) -> dict:
        """Minibatch steps over `n` labelled items, each member on its own
        shuffle; `batch_loss(member, indices)` gives (loss, correct,
        judged). Stops early as `stop_rule` says."""
        if n == 0:  # every pair asked so far was skipped
            return {"loss": None, "gradient_steps": 0, "labelled": 0}
        self._begin()
        per_pass = math.ceil(n / self.p.batch)
        steps = self._steps(n)
        correct = judged = 0
        seen_correct = seen_judged = 0
        loss = torch.zeros(())
        for step in range(steps):
            at = (step % per_pass) * self.p.batch
            if at == 0:
                orders = [torch.randperm(n, generator=self.rng) for _ in self.members]
            loss = torch.zeros(())
            for member, order in zip(self.members, orders):
                member_loss, member_correct, member_judged = batch_loss(member, order[at : at + self.p.batch])
                loss = loss + member_loss
                correct, judged = correct + member_correct, judged + member_judged
            self._step(loss)
            if self.p.stop_rule == "cumulative":
                seen_correct, seen_judged = seen_correct + correct, seen_judged + judged
                correct = judged = 0
                if seen_judged and seen_correct / seen_judged >= self.p.stop_accuracy:
                    steps = step + 1
                    break
            elif (step + 1) % per_pass == 0:
                accuracy = correct / judged if judged else 1.0
                correct = judged = 0
                if accuracy > self.p.stop_accuracy:
                    steps = step + 1
                    break
        return {"loss": float(loss.detach()), "gradient_steps": steps, "labelled": n}


def window_sums(member: torch.nn.Module, segments: torch.Tensor, start: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
    """Σ r̂ over steps [start, start + length) of each (S, D) segment."""
    steps = torch.arange(segments.shape[1])
    mask = (steps[None, :] >= start[:, None]) & (steps[None, :] < (start + length)[:, None])
    return (member(segments) * mask).sum(1)


@dataclass
class Crops:
    """Temporal cropping: each time a pair is drawn, both sides are summed
    over windows of one length, uniform in [min_length, max_length], each
    at its own uniform start. SURF (`reward_model_semi_dataaug.py:436-447`)
    and QPA (`reward_model.py:680-695`) draw one length per pair and two
    starts. SURF stores segments wider than the labelled window and crops
    around it; QPA crops inside it."""

    min_length: int
    max_length: int
    copies: int = 1
    """Crops per drawn pair, each a pair of its own in the loss (QPA's
    `data_aug_ratio` 20, `reward_model.py:723-737`: the batch's per-step r̂
    is computed once and summed under 20 masks; SURF: 1)."""

    def draw(self, n: int, stored: int, rng: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Starts of the first and second windows and their shared length, for `n` pairs."""
        length = torch.randint(self.min_length, self.max_length + 1, (n,), generator=rng)
        start_1 = (torch.rand(n, generator=rng) * (stored - length + 1)).long()
        start_2 = (torch.rand(n, generator=rng) * (stored - length + 1)).long()
        return start_1, start_2, length


class PreferenceLearner(RewardLearner):
    """Pairs of segments with P(first preferred) labels.

    Segments are stored `stored` steps long; the teacher judged the central
    `length` steps (SURF keeps `window` steps either side for cropping)."""

    def __init__(
        self,
        members: list[torch.nn.Module],
        p: TrainParams,
        length: int,
        window: int = 0,
        crops: Crops | None = None,
        seed: int = 0,
    ):
        super().__init__(members, p)
        self.length, self.window = length, window
        self.stored = length + 2 * window
        self.crops = crops
        self.first: torch.Tensor | None = None
        self.second: torch.Tensor | None = None
        self.labels = torch.zeros(0)
        self.rng = torch.Generator().manual_seed(seed)

    def __len__(self) -> int:
        return len(self.labels)

    def add(self, first: torch.Tensor, second: torch.Tensor, labels: np.ndarray) -> None:
        self.first = first if self.first is None else torch.cat([self.first, first])
        self.second = second if self.second is None else torch.cat([self.second, second])
        self.labels = torch.cat([self.labels, torch.as_tensor(labels, dtype=torch.float32)])

    def _central(self, member, segments: torch.Tensor) -> torch.Tensor:
        """Σ r̂ over the window the teacher judged."""
        n = len(segments)
        return window_sums(member, segments, torch.full((n,), self.window), torch.full((n,), self.length))

    def _pair_sums(self, member, first: torch.Tensor, second: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Σ r̂ of both sides of each pair as training sees them: over one
        crop length per pair (`crops.copies` crops of each pair, one after
        another), else over the judged window."""
        if self.crops is None:
            return self._central(member, first), self._central(member, second)
        copies, n = self.crops.copies, len(first)
        r1, r2 = member(first), member(second)  # (n, S) per-step r̂, computed once
        start_1, start_2, length = self.crops.draw(n * copies, self.stored, self.rng)
        steps = torch.arange(self.stored)

        def masked(r: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
            mask = (steps[None, :] >= start[:, None]) & (steps[None, :] < (start + length)[:, None])
            return (r.repeat(copies, 1) * mask).sum(1)

        return masked(r1, start_1), masked(r2, start_2)

    def train(self) -> dict:
        return self._epochs(len(self), self._batch_loss)

    def _batch_loss(self, member, idx: torch.Tensor) -> tuple[torch.Tensor, int, int]:
        s1, s2 = self._pair_sums(member, self.first[idx], self.second[idx])
        y = self.labels[idx].repeat(len(s1) // len(idx))
        loss = bradley_terry_loss(s1, s2, y) + self._l2(member, torch.cat([s1, s2]))
        decided = y != 0.5
        correct = int(((s1 > s2).float() == y)[decided].sum())
        return loss, correct, int(decided.sum())


class RatedSegments(RewardLearner):
    """Segments with the classes the teacher rated them."""

    def __init__(self, members: list[torch.nn.Module], p: TrainParams, seed: int = 0):
        super().__init__(members, p)
        self.segments: torch.Tensor | None = None
        self.classes = torch.zeros(0, dtype=torch.long)
        self.rng = torch.Generator().manual_seed(seed)

    def __len__(self) -> int:
        return len(self.classes)

    def add(self, segments: torch.Tensor, classes: np.ndarray) -> None:
        self.segments = segments if self.segments is None else torch.cat([self.segments, segments])
        self.classes = torch.cat([self.classes, torch.as_tensor(classes, dtype=torch.long)])

    def remap(self, mapping: np.ndarray) -> None:
        """The teacher's classes changed (merged or extended): relabel what we hold."""
        self.classes = torch.as_tensor(mapping, dtype=torch.long)[self.classes]
