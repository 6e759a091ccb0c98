"""The two kinds of online feedback, as the shared loop (`online.py`) calls
them: choose segments, ask the simulated teacher, hand the answers to the
reward learner.

`PreferenceFeedback` counts compared pairs against the budget (answered or
skipped, as B-Pref does); `RatingFeedback` counts rated segments.
"""

from __future__ import annotations

from typing import Literal

from dataclasses import dataclass

import numpy as np
import torch

from .learners import PreferenceLearner
from .segments import Episode, gather, random_windows, select_pairs, select_segments
from .teachers import PreferenceTeacher, RatingTeacher


PAIR_SELECTIONS = ("uniform", "disagreement", "entropy")
SEGMENT_SELECTIONS = ("uniform", "disagreement", "stratified")


class PreferenceFeedback:
    def __init__(
        self,
        learner: PreferenceLearner,
        teacher: PreferenceTeacher,
        selection: str,
        rng: np.random.Generator,
        candidates: int = 10,
        newest: int = 0,
        unlabelled_per_query: int = 0,
    ):
        if selection not in PAIR_SELECTIONS:
            raise ValueError(f"selection: {selection!r}; use {', '.join(PAIR_SELECTIONS)}")
        self.learner, self.teacher, self.selection, self.rng = learner, teacher, selection, rng
        self.candidates, self.newest = candidates, newest
        self.unlabelled_per_query = unlabelled_per_query
        self.queries = 0

    def query(self, pool: list[Episode], n: int, recent_returns: list[float]) -> dict:
        learner = self.learner
        # B-Pref's first query is uniform whatever the selection: an
        # untrained ensemble's disagreement means nothing yet.
        how = "uniform" if self.queries == 0 else self.selection
        self.queries += 1
        first, second = select_pairs(how, pool, learner.members, n, learner.stored, self.rng, self.candidates, self.newest)
        seg1, rewards1 = gather(pool, first, learner.stored)
        seg2, rewards2 = gather(pool, second, learner.stored)
        judged = slice(learner.window, learner.window + learner.length)
        self.teacher.set_margin(recent_returns, len(pool[-1].rewards), learner.length)
        keep, labels = self.teacher.label(rewards1[:, judged], rewards2[:, judged], self.rng)
        keep_t = torch.from_numpy(keep)
        learner.add(seg1[keep_t], seg2[keep_t], labels[keep])
        if self.unlabelled_per_query:
            u1 = random_windows(pool, self.unlabelled_per_query, learner.stored, self.rng)
            u2 = random_windows(pool, self.unlabelled_per_query, learner.stored, self.rng)
            learner.add_unlabelled(gather(pool, u1, learner.stored)[0], gather(pool, u2, learner.stored)[0])
        return {"asked": n, "answered": int(keep.sum()), "selection": how}

    def train(self) -> dict:
        return self.learner.train()


@dataclass
class SegmentSelection:
    how: Literal["stratified", "disagreement", "uniform"] = "stratified"
    """`stratified` (R4), `disagreement` (RbRL's default) or `uniform`."""
    first: Literal["", "stratified", "disagreement", "uniform"] = ""
    """How the first query chooses; empty: as `how`. RbRL's code, like
    B-Pref's, asks its first query uniformly, since an untrained ensemble's
    disagreement means nothing yet (RbRL
    `stable_baselines3/common/on_policy_with_reward_algorithm.py:181-182`)."""
    candidates: int = 10
    """Disagreement: random segments scored per segment asked."""
    top_fraction: float = 0.3
    """Stratified: the share of the pool's episodes, by predicted return, in the top stratum."""
    top_share: float = 1 / 3
    """Stratified: the share of the segments drawn from the top stratum."""
    best_window: float = 0.5
    """Stratified: probability a segment is its episode's highest-predicted window."""
    stratum: Literal["top", "bottom"] = "top"
    """Stratified: which end of the predicted-return order the `top_fraction`
    stratum is: `top` (the paper) or `bottom` (the R4 code's descending sort)."""
    window_search: Literal["all", "skip_first"] = "all"
    """Stratified: the highest-predicted window among `all` starts (the
    paper), or never start 0 unless the episode is one window long
    (`skip_first`, the R4 code's `max_sum_subarray`)."""


class RatingFeedback:
    def __init__(self, learner, teacher: RatingTeacher, selection: SegmentSelection, segment: int, rng: np.random.Generator):
        for field, how in (("how", selection.how), ("first", selection.first or selection.how)):
            if how not in SEGMENT_SELECTIONS:
                raise ValueError(f"selection.{field}: {how!r}; use {', '.join(SEGMENT_SELECTIONS)}")
        self.learner, self.teacher, self.selection = learner, teacher, selection
        self.segment, self.rng = segment, rng
        self.queries = 0

    def query(self, pool: list[Episode], n: int, recent_returns: list[float]) -> dict:
        s = self.selection
        how = (s.first or s.how) if self.queries == 0 else s.how
        self.queries += 1
        windows = select_segments(
            how, pool, self.learner.members, n, self.segment, self.rng, s.candidates, s.top_fraction, s.top_share, s.best_window,
            s.stratum, s.window_search,
        )
        segments, rewards = gather(pool, windows, self.segment)
        classes, remap = self.teacher.rate(rewards, len(pool[-1].rewards))
        if remap is not None:
            self.learner.remap(remap)
        keep = classes >= 0
        self.learner.add(segments[torch.from_numpy(keep)], classes[keep])
        return {"asked": n, "answered": int(keep.sum()), "classes": self.teacher.n_classes, "selection": how}

    def train(self) -> dict:
        return self.learner.train()
