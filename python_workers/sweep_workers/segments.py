"""Trajectory segments for online queries, and the query selectors.

A query is a window of `length` steps out of a recent episode: one window
for a rating, two for a preference. Selectors choose which windows to ask
about, given the current reward ensemble:

- preferences: uniform, disagreement (std over members of P(first ≻ second))
  and entropy (mean over members of the Bradley–Terry entropy), as B-Pref;
  QPA's policy-aligned choice is `uniform` over only the newest episodes.
- ratings: uniform, disagreement (std over members of the predicted
  segment return), and R4's stratified sampling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class Episode:
    obs_act: np.ndarray
    """(T, D) float32: [s_t, a_t] per step."""
    rewards: np.ndarray
    """(T,) true rewards."""

    @property
    def ret(self) -> float:
        return float(self.rewards.sum())


@dataclass
class Windows:
    """Which windows: episode index into the pool and first step of each."""

    episode: np.ndarray
    start: np.ndarray

    def __len__(self) -> int:
        return len(self.episode)

    def take(self, keep: np.ndarray) -> "Windows":
        return Windows(self.episode[keep], self.start[keep])


def gather(pool: list[Episode], w: Windows, length: int) -> tuple[torch.Tensor, np.ndarray]:
    """The windows' [s, a] as a (N, length, D) tensor and their (N, length) true rewards."""
    obs_act = np.stack([pool[e].obs_act[s : s + length] for e, s in zip(w.episode, w.start)])
    rewards = np.stack([pool[e].rewards[s : s + length] for e, s in zip(w.episode, w.start)])
    return torch.from_numpy(obs_act), rewards


def random_windows(pool: list[Episode], n: int, length: int, rng: np.random.Generator, newest: int = 0) -> Windows:
    """`n` windows from episodes drawn with replacement (from the `newest`
    episodes only, if > 0), each at a uniform start."""
    first = max(0, len(pool) - newest) if newest else 0
    candidates = [i for i in range(first, len(pool)) if len(pool[i].rewards) >= length]
    if not candidates:
        raise ValueError(f"no episode of at least {length} steps to query")
    episode = rng.choice(candidates, size=n)
    start = np.array([rng.integers(0, len(pool[e].rewards) - length + 1) for e in episode], dtype=int)
    return Windows(episode, start)


def member_returns(members: list[torch.nn.Module], segments: torch.Tensor) -> torch.Tensor:
    """(M, N) predicted segment returns, one row per ensemble member."""
    with torch.no_grad():
        return torch.stack([m(segments).sum(-1) for m in members])


def _top(scores: torch.Tensor, n: int) -> np.ndarray:
    return torch.argsort(scores, descending=True)[:n].numpy()


def select_pairs(
    how: str,
    pool: list[Episode],
    members: list[torch.nn.Module],
    n: int,
    length: int,
    rng: np.random.Generator,
    candidates: int = 10,
    newest: int = 0,
) -> tuple[Windows, Windows]:
    """`n` pairs of windows chosen `how` (uniform, disagreement, entropy)
    from `candidates × n` random pairs."""
    if how == "uniform":
        return random_windows(pool, n, length, rng, newest), random_windows(pool, n, length, rng, newest)
    first = random_windows(pool, n * candidates, length, rng, newest)
    second = random_windows(pool, n * candidates, length, rng, newest)
    r1 = member_returns(members, gather(pool, first, length)[0])
    r2 = member_returns(members, gather(pool, second, length)[0])
    keep = _top(pair_scores(how, r1, r2), n)
    return first.take(keep), second.take(keep)


def pair_scores(how: str, r1: torch.Tensor, r2: torch.Tensor) -> torch.Tensor:
    """How informative each pair looks, from (M, N) member returns of both sides."""
    p_first = torch.sigmoid(r1 - r2)
    if how == "disagreement":
        return p_first.std(0, unbiased=False)
    if how == "entropy":
        p = p_first.clamp(1e-12, 1 - 1e-12)
        return -(p * p.log() + (1 - p) * (1 - p).log()).mean(0)
    raise ValueError(f"unknown pair selection {how!r}; use uniform, disagreement or entropy")


def select_segments(
    how: str,
    pool: list[Episode],
    members: list[torch.nn.Module],
    n: int,
    length: int,
    rng: np.random.Generator,
    candidates: int = 10,
    top_fraction: float = 0.3,
    top_share: float = 1 / 3,
    best_window: float = 0.5,
    stratum: str = "top",
    window_search: str = "all",
) -> Windows:
    """`n` windows to rate, chosen `how` (uniform, disagreement, stratified)."""
    if how == "uniform":
        return random_windows(pool, n, length, rng)
    if how == "disagreement":
        w = random_windows(pool, n * candidates, length, rng)
        scores = member_returns(members, gather(pool, w, length)[0]).std(0, unbiased=False)
        return w.take(_top(scores, n))
    if how == "stratified":
        return stratified(pool, members, n, length, rng, top_fraction, top_share, best_window, stratum, window_search)
    raise ValueError(f"unknown segment selection {how!r}; use uniform, disagreement or stratified")


def stratified(
    pool: list[Episode],
    members: list[torch.nn.Module],
    n: int,
    length: int,
    rng: np.random.Generator,
    top_fraction: float = 0.3,
    top_share: float = 1 / 3,
    best_window: float = 0.5,
    stratum: str = "top",
    window_search: str = "all",
) -> Windows:
    """R4's stratified sampling (paper, Appendix "Stratified Sampling
    Heuristic"): sort the pool's episodes by predicted return; take
    `top_share` of the windows from the top `top_fraction` and the rest from
    the others, without replacement while a stratum lasts; each window is,
    with probability `best_window`, the one of highest predicted return,
    else at a uniform start.

    The paper says top 30%; the reference code's descending sort makes its
    stratum the bottom 30% (`stratum="bottom"`). The reference's best-window
    search also never considers start 0 unless the episode is one window
    long (`window_search="skip_first"`); the paper's considers every start."""
    if stratum not in ("top", "bottom"):
        raise ValueError(f"stratum: {stratum!r}; use top or bottom")
    if window_search not in ("all", "skip_first"):
        raise ValueError(f"window_search: {window_search!r}; use all or skip_first")
    usable = np.array([i for i in range(len(pool)) if len(pool[i].rewards) >= length])
    if len(usable) == 0:
        raise ValueError(f"no episode of at least {length} steps to query")
    per_step = [_ensemble_rewards(members, pool[i].obs_act) for i in usable]
    order = usable[np.argsort([-r.sum() for r in per_step], kind="stable")]
    n_top_episodes = max(1, int(round(top_fraction * len(order))))
    if stratum == "top":
        top, rest = order[:n_top_episodes], order[n_top_episodes:]
    else:
        top, rest = order[len(order) - n_top_episodes :], order[: len(order) - n_top_episodes]
    if len(rest) == 0:
        rest = top
    n_top = int(round(n * top_share))
    chosen = np.concatenate([_draw(top, n_top, rng), _draw(rest, n - n_top, rng)])
    rewards_of = dict(zip(usable.tolist(), per_step))
    starts = []
    for e in chosen:
        steps = len(pool[e].rewards)
        if rng.random() < best_window:
            sums = np.convolve(rewards_of[int(e)], np.ones(length), mode="valid")
            if window_search == "skip_first" and len(sums) > 1:
                starts.append(1 + int(np.argmax(sums[1:])))
            else:
                starts.append(int(np.argmax(sums)))
        else:
            starts.append(int(rng.integers(0, steps - length + 1)))
    return Windows(chosen.astype(int), np.array(starts, dtype=int))


def _draw(stratum: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """`k` from `stratum`, without replacement until it runs out."""
    if k <= len(stratum):
        return rng.choice(stratum, size=k, replace=False)
    return np.concatenate([rng.permutation(stratum), rng.choice(stratum, size=k - len(stratum))])


def _ensemble_rewards(members: list[torch.nn.Module], obs_act: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        x = torch.from_numpy(obs_act)
        return torch.stack([m(x) for m in members]).mean(0).numpy()
