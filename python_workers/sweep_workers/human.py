"""Human ratings in the released R4 format, and synthetic annotators that
write the same format.

The paper's appendix "Dataset Overview" describes a folder
`<Env_name>_Human` holding, per participant X, three index-aligned pickled
lists: `pX_labels.pkl` (the participant's own ratings, on their own scale,
possibly negative; `None` where they skipped a clip), `pX_returns.pkl`
(true returns) and `pX_state_action_pairs.pkl` (one T×(obs+act) array per
trajectory). The reference code reads the same files under the names
`trajectories_(0, 0, 1.0, 1.0)_pX_<kind>.pkl`; both are accepted.

Each annotator's labels become ordinal classes 0..K-1 by sorted order of
their distinct values (the reference uses `set()` order, which is sorted
only by accident of hashing).
"""

from __future__ import annotations

import math
import pickle
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

KINDS = ("labels", "returns", "state_action_pairs")
_NAME = re.compile(r"^(?:trajectories_\(0, 0, 1\.0, 1\.0\)_)?p(\d+)_(labels|returns|state_action_pairs)\.pkl$")


@dataclass
class Annotator:
    participant: int
    raw_labels: list
    classes: np.ndarray  # ordinal class per kept trajectory
    returns: np.ndarray
    trajectories: list[np.ndarray]
    skipped: int

    @property
    def n_classes(self) -> int:
        return int(self.classes.max()) + 1 if len(self.classes) else 0


def _skipped(label) -> bool:
    return label is None or (isinstance(label, float) and math.isnan(label))


def load_human(folder: str | Path) -> list[Annotator]:
    """Every participant in `folder`, in participant order."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"no human-ratings folder at {folder}")
    files: dict[int, dict[str, Path]] = {}
    for path in folder.iterdir():
        m = _NAME.match(path.name)
        if m:
            files.setdefault(int(m.group(1)), {})[m.group(2)] = path
    if not files:
        raise ValueError(f"{folder}: no pX_labels.pkl / pX_returns.pkl / pX_state_action_pairs.pkl files")
    annotators = []
    for participant in sorted(files):
        kinds = files[participant]
        missing = [k for k in KINDS if k not in kinds]
        if missing:
            raise ValueError(f"{folder}: participant p{participant} lacks {', '.join(missing)}")
        data = {}
        for kind in KINDS:
            with open(kinds[kind], "rb") as f:
                data[kind] = list(pickle.load(f))
        lengths = {k: len(v) for k, v in data.items()}
        if len(set(lengths.values())) != 1:
            raise ValueError(f"{folder}: participant p{participant}: lists are not index-aligned: {lengths}")
        keep = [i for i, label in enumerate(data["labels"]) if not _skipped(label)]
        raw = [data["labels"][i] for i in keep]
        scale = sorted(set(raw))
        rank = {value: c for c, value in enumerate(scale)}
        annotators.append(
            Annotator(
                participant=participant,
                raw_labels=raw,
                classes=np.array([rank[v] for v in raw], dtype=np.int64),
                returns=np.array([float(data["returns"][i]) for i in keep]),
                trajectories=[np.asarray(data["state_action_pairs"][i], dtype=np.float32) for i in keep],
                skipped=len(data["labels"]) - len(keep),
            )
        )
    return annotators


def write_synthetic_annotators(
    folder: str | Path,
    returns: np.ndarray,
    trajectories: list[np.ndarray],
    n_participants: int,
    rng: np.random.Generator,
    clips_per_participant: int = 100,
    skip_rate: float = 0.05,
    confusion: float = 0.1,
) -> list[int]:
    """Writes `n_participants` annotators in the released format; returns
    each one's number of classes (a class may go unused).

    Each annotator rates a random subset of the given trajectories on a
    scale of their own: 4-12 classes, an arbitrary (possibly negative)
    offset and step, class edges at random quantiles of the returns (so
    classes are imbalanced), a `confusion` chance of rating a clip one class
    off (so similar returns get different ratings), and skipped clips.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    scales = []
    for p in range(1, n_participants + 1):
        k = int(rng.integers(4, 13))
        scales.append(k)
        pick = rng.choice(len(returns), size=min(clips_per_participant, len(returns)), replace=False)
        g = returns[pick]
        cuts = np.sort(rng.uniform(0.05, 0.95, size=k - 1))
        edges = np.quantile(g, cuts)
        classes = np.searchsorted(edges, g, side="right")
        off = rng.random(len(g)) < confusion
        classes = np.clip(classes + np.where(off, rng.choice([-1, 1], size=len(g)), 0), 0, k - 1)
        offset, step = int(rng.integers(-5, 3)), int(rng.integers(1, 4))
        labels: list = [int(offset + step * c) for c in classes]
        for i in np.flatnonzero(rng.random(len(g)) < skip_rate):
            labels[i] = None
        for kind, values in (
            ("labels", labels),
            ("returns", [float(x) for x in g]),
            ("state_action_pairs", [trajectories[i] for i in pick]),
        ):
            with open(folder / f"p{p}_{kind}.pkl", "wb") as f:
                pickle.dump(values, f)
    return scales
