"""Simulated raters for the offline setting: return bins, balanced class
sampling, label noise and class imbalance.

A rater maps a trajectory's true (undiscounted) return to an ordinal class
0..K-1 through bin edges b: class k holds b[k] <= G < b[k+1], the paper's
rule (r4-paper.tex:373), with the top edge included in the last class; or,
as the reference code (`lo <= G <= hi` per bin, IRLL/R4 `src/main.py:137`),
inclusive edges, which make a return on a shared edge a member of both
classes (`edge_members`). Returns outside [b[0], b[-1]] are not rated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence, TypeVar

import numpy as np

T = TypeVar("T")

# The reference code's configs/bins.json (used in the paper's offline runs).
PAPER_BINS: dict[str, list[float]] = {
    "reacher": [-100, -40, -25, -10, 0],
    "inverted_double_pendulum": [0, 100, 500, 1000, 10000],
    "half_cheetah": [-500, -250, 0, 250, 700, 3000, 6000],
    # Not in the paper or the reference code; our choice. Hopper-v5 pays
    # about 1 per step alive plus forward progress: a falling policy
    # scores under 200, one that stands 200-500, a hopping one 500-1000,
    # and a good runner 1000-4000.
    "hopper": [0, 200, 500, 1000, 2000, 4000],
}


def equal_width_edges(lo: float, hi: float, n: int) -> list[float]:
    """`n` classes of equal width on [lo, hi]."""
    if n < 2 or not hi > lo:
        raise ValueError(f"need n >= 2 and hi > lo, got n={n}, [{lo}, {hi}]")
    return list(np.linspace(lo, hi, n + 1))


def edge_members(returns: np.ndarray, edges: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """Inclusive edges (the reference code): `(index, classes)`, one entry
    per (trajectory, class) with b[k] <= G <= b[k+1], so a return on a
    shared edge appears under both classes; for `balanced_sample`."""
    returns = np.asarray(returns, dtype=np.float64)
    index, classes = [], []
    for k in range(len(edges) - 1):
        inside = np.flatnonzero((returns >= edges[k]) & (returns <= edges[k + 1]))
        index.append(inside)
        classes.append(np.full(len(inside), k))
    return np.concatenate(index), np.concatenate(classes)


def classify(returns: np.ndarray, edges: list[float]) -> np.ndarray:
    """Class of each return, or -1 outside [edges[0], edges[-1]]."""
    returns = np.asarray(returns, dtype=np.float64)
    inner = np.asarray(edges[1:-1])
    classes = np.searchsorted(inner, returns, side="right")
    outside = (returns < edges[0]) | (returns > edges[-1])
    return np.where(outside, -1, classes)


@dataclass
class RatedSet:
    """Indices into a dataset, with the class each is labelled as."""

    indices: np.ndarray
    classes: np.ndarray
    n_classes: int

    def by_class(self) -> list[np.ndarray]:
        return [self.indices[self.classes == c] for c in range(self.n_classes)]


def balanced_sample(
    classes: np.ndarray,
    n_classes: int,
    total: int,
    rng: np.random.Generator,
    imbalance: float | None = None,
    index: np.ndarray | None = None,
) -> RatedSet:
    """About `total` trajectories spread over the classes.

    Uniform: `total // K` per class, the remainder to the last classes (the
    reference's split). With `imbalance = f`, the first class gets a
    fraction f of the total and the rest share the remainder evenly.
    Classes with fewer trajectories than their share are sampled with
    replacement; classes with none are left out. `classes[i]` is the class
    of trajectory `index[i]` (default: of trajectory i).
    """
    present = [c for c in range(n_classes) if np.any(classes == c)]
    if len(present) < 2:
        raise ValueError(f"only {len(present)} class(es) have trajectories; a rater needs two or more")
    if imbalance is None:
        shares = [total // n_classes] * n_classes
        for i in range(total - sum(shares)):
            shares[n_classes - 1 - i % n_classes] += 1
    else:
        if not 0 < imbalance < 1:
            raise ValueError(f"imbalance must be in (0, 1), got {imbalance}")
        first = int(round(imbalance * total))
        rest = (total - first) // max(1, n_classes - 1)
        shares = [first] + [rest] * (n_classes - 1)
    idx, cls = [], []
    for c in present:
        pool = np.flatnonzero(classes == c) if index is None else index[classes == c]
        take = rng.choice(pool, size=shares[c], replace=len(pool) < shares[c])
        idx.append(take)
        cls.append(np.full(len(take), c))
    return RatedSet(np.concatenate(idx), np.concatenate(cls), n_classes)


def add_label_noise(rated: RatedSet, eta: float, rng: np.random.Generator, kind: str = "reassign") -> RatedSet:
    """`reassign` (the paper, r4-paper.tex:1288): moves a fraction `eta` of
    the labels to a neighbouring class, up or down with probability ½ each;
    edge classes can only move inward.

    `swap` (the reference, IRLL/R4 `src/main.py:178-203`): ⌊eta·N⌋ times,
    a uniform class and a neighbour of it (inward from an edge class, else
    up or down with probability ½) trade one random member each, so class
    sizes stay as they are and a swap mislabels two trajectories.
    """
    if not 0 <= eta <= 1:
        raise ValueError(f"label noise must be in [0, 1], got {eta}")
    if kind == "swap":
        return _swap_labels(rated, eta, rng)
    if kind != "reassign":
        raise ValueError(f"label noise kind: {kind!r}; use reassign or swap")
    classes = rated.classes.copy()
    n_noisy = int(round(eta * len(classes)))
    chosen = rng.choice(len(classes), size=n_noisy, replace=False)
    step = np.where(rng.random(n_noisy) < 0.5, -1, 1)
    moved = classes[chosen] + step
    moved = np.where(moved < 0, 1, moved)
    moved = np.where(moved >= rated.n_classes, rated.n_classes - 2, moved)
    classes[chosen] = moved
    return RatedSet(rated.indices.copy(), classes, rated.n_classes)


def _swap_labels(rated: RatedSet, eta: float, rng: np.random.Generator) -> RatedSet:
    classes = rated.classes.copy()
    present = np.unique(classes)  # the reference's bins, which are never empty
    last = len(present) - 1
    for _ in range(int(eta * len(classes))):
        src = int(rng.integers(len(present)))
        if src == 0:
            dst = 1
        elif src == last:
            dst = src - 1
        else:
            dst = src + 1 if rng.random() < 0.5 else src - 1
        i = rng.choice(np.flatnonzero(classes == present[src]))
        j = rng.choice(np.flatnonzero(classes == present[dst]))
        classes[i], classes[j] = present[dst], present[src]
    return RatedSet(rated.indices.copy(), classes, rated.n_classes)


def stack_columns(groups: Sequence[T], n_stacks: int, pick: Callable[[T, int], T]) -> list[T]:
    """R4's stacks, the items its rMSE ranks (the reference's
    BinRankingDataset; paper, "Ranked Return Regression"): `n_stacks` rows
    holding one item of each non-empty class, drawn with replacement
    within the class by `pick(members, n_stacks)`. Returns the columns,
    one per class in class order, for the caller to stack (offline on
    numpy's RNG, online on torch's)."""
    return [pick(g, n_stacks) for g in groups if len(g)]


def stacks(rated: RatedSet, n_stacks: int, rng: np.random.Generator) -> np.ndarray:
    """`n_stacks` × K indices into the dataset: column k from the k-th present class (`stack_columns`)."""
    return np.stack(stack_columns(rated.by_class(), n_stacks, lambda g, n: rng.choice(g, size=n)), axis=1)
