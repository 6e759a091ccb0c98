"""Trajectory datasets: written by the `collect` stage, read by `train`.

A dataset is one compressed `.npz` with every step's observation and action
flattened, episode offsets into them, and each episode's undiscounted and
discounted true return; `dataset.json` beside it records its SHA-256, so a
reader can check it is the file the collect job wrote.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

FILE = "dataset.npz"


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save(folder: Path, episodes: list[dict], meta: dict) -> dict:
    folder.mkdir(parents=True, exist_ok=True)
    lengths = np.array([len(e["obs"]) for e in episodes], dtype=np.int64)
    tmp = folder / ("." + FILE + ".tmp.npz")
    np.savez_compressed(
        tmp,
        obs=np.concatenate([e["obs"] for e in episodes]),
        act=np.concatenate([e["act"] for e in episodes]),
        offsets=np.concatenate([[0], np.cumsum(lengths)]),
        returns=np.array([e["return"] for e in episodes]),
        discounted_returns=np.array([e["discounted_return"] for e in episodes]),
    )
    tmp.replace(folder / FILE)
    info = {**meta, "file": FILE, "sha256": sha256(folder / FILE), "episodes": len(episodes), "steps": int(lengths.sum())}
    (folder / "dataset.json").write_text(json.dumps(info, indent=2))
    return info


@dataclass
class Dataset:
    obs_act: torch.Tensor  # (steps, obs + act)
    offsets: np.ndarray  # (episodes + 1,)
    returns: np.ndarray
    discounted_returns: np.ndarray

    @property
    def n_episodes(self) -> int:
        return len(self.returns)

    def steps_of(self, episodes: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The steps of `episodes`, flattened: step indices, which of the
        given episodes each belongs to, and the step's time within it."""
        starts, ends = self.offsets[episodes], self.offsets[episodes + 1]
        lengths = ends - starts
        owner = np.repeat(np.arange(len(episodes)), lengths)
        t = np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths)
        return torch.from_numpy(starts[owner] + t), torch.from_numpy(owner), torch.from_numpy(t)


def load(folder: Path) -> Dataset:
    info = json.loads((folder / "dataset.json").read_text())
    path = folder / info["file"]
    if sha256(path) != info["sha256"]:
        raise ValueError(f"{path}: contents do not match the hash its collect job recorded")
    with np.load(path) as z:
        obs_act = np.concatenate([z["obs"], z["act"]], axis=1)
        return Dataset(torch.from_numpy(obs_act), z["offsets"], z["returns"], z["discounted_returns"])


def predicted_returns(model: torch.nn.Module, data: Dataset, episodes: np.ndarray, gamma: float | None) -> torch.Tensor:
    """Σ_t γ^t r̂(s_t, a_t) per episode (undiscounted when gamma is None),
    computed on the flattened steps, so no padding is needed."""
    steps, owner, t = data.steps_of(episodes)
    r = model(data.obs_act[steps])
    if gamma is not None:
        r = r * torch.pow(torch.tensor(gamma), t.to(r.dtype))
    return torch.zeros(len(episodes), dtype=r.dtype).index_add(0, owner, r)
