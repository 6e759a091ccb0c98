"""Asking the simulated teacher, as every online method's `query` does
after choosing what to ask: gather the chosen windows of the pool, ask,
and hand the answers to the reward learner.

`ask_preferences` serves the pair methods (PEBBLE, SURF, QPA),
`ask_ratings` and `SegmentSelection` the rating methods (R4, RbRL).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from .learners import PreferenceLearner
from .params import Count, Fraction
from .segments import Episode, Windows, gather, select_segments
from .teachers import PreferenceTeacher, RatingTeacher

PAIR_SELECTIONS = ("uniform", "disagreement", "entropy")
SEGMENT_SELECTIONS = ("uniform", "disagreement", "stratified")


def check_pair_selection(selection: str) -> None:
    if selection not in PAIR_SELECTIONS:
        raise ValueError(f"selection: {selection!r}; use {', '.join(PAIR_SELECTIONS)}")


def ask_preferences(
    teacher: PreferenceTeacher,
    learner: PreferenceLearner,
    pool: list[Episode],
    first: Windows,
    second: Windows,
    recent_returns: list[float],
    rng: np.random.Generator,
) -> int:
    """The teacher compares each pair on the window it judges (the central
    `learner.length` steps of the stored ones), its thresholds set from the
    recent returns (B-Pref `train_PEBBLE.py:274-276`); the answered pairs
    join the learner. Returns how many were answered."""
    seg1, rewards1 = gather(pool, first, learner.stored)
    seg2, rewards2 = gather(pool, second, learner.stored)
    judged = slice(learner.window, learner.window + learner.length)
    teacher.set_margin(recent_returns, len(pool[-1].rewards), learner.length)
    keep, labels = teacher.label(rewards1[:, judged], rewards2[:, judged], rng)
    keep_t = torch.from_numpy(keep)
    learner.add(seg1[keep_t], seg2[keep_t], labels[keep])
    return int(keep.sum())


def ask_ratings(teacher: RatingTeacher, learner, pool: list[Episode], windows: Windows, length: int) -> int:
    """The teacher rates each window; when its classes change (merged or
    extended) the learner's held ratings follow; the rated windows join the
    learner. Returns how many were rated."""
    segments, rewards = gather(pool, windows, length)
    classes, remap = teacher.rate(rewards, len(pool[-1].rewards))
    if remap is not None:
        learner.remap(remap)
    keep = classes >= 0
    learner.add(segments[torch.from_numpy(keep)], classes[keep])
    return int(keep.sum())


@dataclass
class SegmentSelection:
    how: Literal["stratified", "disagreement", "uniform"] = "stratified"
    """`stratified` (R4), `disagreement` (RbRL's default) or `uniform`."""
    first: Literal["", "stratified", "disagreement", "uniform"] = ""
    """How the first query chooses; empty: as `how`. RbRL's code, like
    B-Pref's, asks its first query uniformly, since an untrained ensemble's
    disagreement means nothing yet (RbRL
    `stable_baselines3/common/on_policy_with_reward_algorithm.py:181-182`)."""
    candidates: Count = 10
    """Disagreement: random segments scored per segment asked."""
    top_fraction: Fraction = 0.3
    """Stratified: the share of the pool's episodes, by predicted return, in the top stratum."""
    top_share: Fraction = 1 / 3
    """Stratified: the share of the segments drawn from the top stratum."""
    best_window: Fraction = 0.5
    """Stratified: probability a segment is its episode's highest-predicted window."""
    stratum: Literal["top", "bottom"] = "top"
    """Stratified: which end of the predicted-return order the `top_fraction`
    stratum is: `top` (the paper) or `bottom` (the R4 code's descending sort)."""
    window_search: Literal["all", "skip_first"] = "all"
    """Stratified: the highest-predicted window among `all` starts (the
    paper), or never start 0 unless the episode is one window long
    (`skip_first`, the R4 code's `max_sum_subarray`)."""

    def check(self) -> None:
        for name, how in (("how", self.how), ("first", self.first or self.how)):
            if how not in SEGMENT_SELECTIONS:
                raise ValueError(f"selection.{name}: {how!r}; use {', '.join(SEGMENT_SELECTIONS)}")

    def choose(self, query: int, pool: list[Episode], members: list, n: int, length: int, rng: np.random.Generator) -> tuple[Windows, str]:
        """The windows of query number `query` (0 first) and how they were chosen."""
        how = (self.first or self.how) if query == 0 else self.how
        windows = select_segments(
            how, pool, members, n, length, rng, self.candidates, self.top_fraction, self.top_share, self.best_window,
            self.stratum, self.window_search,
        )
        return windows, how
