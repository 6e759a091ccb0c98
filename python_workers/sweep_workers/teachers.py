"""Simulated teachers for online feedback, from the true per-step rewards of
the segments they are shown.

`RatingTeacher` rates single segments (R4, RbRL): the class of the segment's
return scaled to a whole episode, with the paper's dynamic classes — fine
edges for the first ratings, then merged into coarse ones, and a new class
when a return falls outside the edges.

`PreferenceTeacher` compares pairs of segments (PEBBLE, SURF, QPA) with the
B-Pref variants: rational or Boltzmann-noisy (β), myopic (γ), mistakes,
skips and "equally good" answers.
"""

from __future__ import annotations

from typing import Literal

from dataclasses import dataclass, field

import numpy as np

from .params import Fraction, NonNegative


def classify_half_open(values: np.ndarray, edges: list[float]) -> np.ndarray:
    """Class i holds values in [edges[i], edges[i+1]) (the online reference's
    convention); callers extend the edges first, so every value has one."""
    return np.searchsorted(np.asarray(edges), values, side="right") - 1


@dataclass
class RatingTeacherParams:
    start_edges: list[float] = field(default_factory=lambda: [0, 100, 200, 300, 400, 500, 600, 700, 800, 900, 1000])
    """Class edges on the episode-scaled segment return for the first `switch_after` ratings."""
    end_edges: list[float] = field(default_factory=list)
    """Coarser edges after `switch_after` ratings, each of them one of the start edges; empty keeps the start edges (fixed classes)."""
    switch_after: int = 40
    """Ratings given with the start edges before merging (the paper: 40)."""
    extend: bool = True
    """A return outside the edges opens a new class of the outermost class's width
    (the reference code drops such segments)."""


class RatingTeacher:
    """Rates a segment by the class of `return × episode_length / segment_length`.

    Scaling puts a 50-step segment on the 0–1000 scale of a DMC episode, the
    scale the paper gives its edges on."""

    def __init__(self, p: RatingTeacherParams):
        if sorted(p.start_edges) != list(p.start_edges) or len(p.start_edges) < 2:
            raise ValueError(f"start_edges must be at least two increasing values, got {p.start_edges}")
        if p.end_edges and not set(p.end_edges) <= set(p.start_edges):
            missing = sorted(set(p.end_edges) - set(p.start_edges))
            raise ValueError(f"every end edge must be a start edge (so classes merge), not {missing}")
        self.p = p
        self.edges = [float(e) for e in p.start_edges]
        self.rated = 0
        self.merged = not p.end_edges

    @property
    def n_classes(self) -> int:
        return len(self.edges) - 1

    def rate(self, rewards: np.ndarray, episode_length: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Classes of (N, H) segments' true rewards (-1 for one the teacher
        does not rate), and, when the classes changed, the map old class →
        new class that the learner applies to the ratings it already holds."""
        rewards = np.asarray(rewards, dtype=float)
        scaled = rewards.sum(1) * episode_length / rewards.shape[1]
        remap = None
        if not self.merged and self.rated >= self.p.switch_after:
            remap = self._merge()
        if self.p.extend:
            shift = self._extend(scaled)
            if shift is not None:
                remap = shift if remap is None else shift[remap]
        classes = classify_half_open(scaled, self.edges)
        classes[(classes < 0) | (classes >= self.n_classes)] = -1
        self.rated += int((classes >= 0).sum())
        return classes, remap

    def _merge(self) -> np.ndarray:
        """Switch to the end edges; fine class [a, b) joins the coarse class holding a."""
        old = self.edges
        coarse = [float(e) for e in self.p.end_edges]
        # Classes the fine edges gained by extension stay as they are.
        coarse = sorted(set(coarse) | {e for e in old if e < coarse[0] or e > coarse[-1]})
        self.edges = coarse
        self.merged = True
        return classify_half_open(np.asarray(old[:-1]), coarse)

    def _extend(self, scaled: np.ndarray) -> np.ndarray | None:
        lo, hi, before = self.edges[0], self.edges[-1], self.n_classes
        added_below = 0
        while scaled.size and scaled.min() < self.edges[0]:
            width = self.edges[1] - self.edges[0]
            self.edges.insert(0, self.edges[0] - width)
            added_below += 1
        while scaled.size and scaled.max() >= self.edges[-1]:
            width = self.edges[-1] - self.edges[-2]
            self.edges.append(self.edges[-1] + width)
        if (lo, hi) == (self.edges[0], self.edges[-1]):
            return None
        return np.arange(before) + added_below


@dataclass
class PreferenceTeacherParams:
    """B-Pref's scripted teacher (Lee et al., 2021); the defaults are its oracle."""

    beta: float = -1.0
    """≤ 0: rational (the better sum wins); > 0: Bernoulli(σ(β·(R2 − R1))) for "second better"."""
    gamma: Fraction = 1.0
    """Myopia: step t of H counts γ^(H−1−t), so recent steps weigh more."""
    eps_mistake: Fraction = 0.0
    """Probability of flipping a label."""
    eps_skip: NonNegative = 0.0
    """Skip pairs whose better return is below eps_skip × the typical segment return."""
    eps_equal: NonNegative = 0.0
    """Call pairs closer than eps_equal × the typical segment return equally good (label ½)."""
    thresholds: Literal["once", "twice"] = "once"
    """`once`: the skip and equal thresholds are ε × the typical segment
    return at every query; `twice`: ε² × it after the first query, as
    B-Pref's code multiplies by ε again (BPref `train_PEBBLE.py:274-276`;
    SURF and QPA keep it)."""
    tie: Literal["first", "half"] = "first"
    """The rational label of a pair of equal (γ-weighted) returns. `first`:
    the first segment is preferred, B-Pref's hard label 1·(R1 < R2) (BPref
    `reward_model.py:403`, QPA `reward_model.py:529`); `half`: label ½
    (sweep before it followed B-Pref)."""


class PreferenceTeacher:
    """Labels are P(first segment preferred): 1, 0, or ½ for "equal" (and, with `tie: half`, for equal returns).

    The skip and equal thresholds are ε × the mean true return of recent
    episodes scaled to a segment (`set_margin`). B-Pref multiplies by ε a
    second time after the first query; `thresholds: twice` does too."""

    def __init__(self, p: PreferenceTeacherParams):
        if p.tie not in ("first", "half"):
            raise ValueError(f"tie: {p.tie!r}; use first or half")
        if p.thresholds not in ("once", "twice"):
            raise ValueError(f"thresholds: {p.thresholds!r}; use once or twice")
        self.p = p
        self.margin = 0.0
        self.queries = 0

    def set_margin(self, recent_returns: list[float], episode_length: int, segment_length: int) -> None:
        """Called once per query, before `label`."""
        self.queries += 1
        if recent_returns:
            self.margin = float(np.mean(recent_returns)) * segment_length / episode_length

    def _threshold(self, eps: float) -> float:
        return self.margin * eps * (eps if self.p.thresholds == "twice" and self.queries > 1 else 1.0)

    def label(self, rewards_1: np.ndarray, rewards_2: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """For (N, H) true rewards of both sides: which pairs are answered,
        and their labels."""
        r1, r2 = np.asarray(rewards_1, dtype=float), np.asarray(rewards_2, dtype=float)
        sum1, sum2 = r1.sum(1), r2.sum(1)
        keep = np.ones(len(r1), dtype=bool)
        if self.p.eps_skip > 0:
            keep = np.maximum(sum1, sum2) > self._threshold(self.p.eps_skip)
        h = r1.shape[1]
        weights = self.p.gamma ** np.arange(h - 1, -1, -1)
        m1, m2 = (r1 * weights).sum(1), (r2 * weights).sum(1)
        if self.p.beta > 0:
            p_second = 1.0 / (1.0 + np.exp(-self.p.beta * (m2 - m1)))
            labels = (rng.random(len(r1)) >= p_second).astype(float)
        else:
            labels = (m1 >= m2).astype(float) if self.p.tie == "first" else (m1 > m2).astype(float)
            if self.p.tie == "half":
                labels[m1 == m2] = 0.5
        if self.p.eps_mistake > 0:
            flip = rng.random(len(r1)) < self.p.eps_mistake
            labels[flip] = 1.0 - labels[flip]
        if self.p.eps_equal > 0:
            labels[np.abs(sum1 - sum2) < self._threshold(self.p.eps_equal)] = 0.5
        return keep, labels
