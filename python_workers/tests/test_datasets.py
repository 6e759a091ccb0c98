"""Datasets: round trip, integrity check, predicted returns."""

import json

import numpy as np
import pytest
import torch

from sweep_workers import datasets


def episodes(rng, n=5):
    out = []
    for i in range(n):
        t = int(rng.integers(2, 6))
        out.append({"obs": rng.normal(size=(t, 3)).astype(np.float32), "act": rng.normal(size=(t, 1)).astype(np.float32), "return": float(i), "discounted_return": float(i) * 0.9})
    return out


def test_round_trip_and_steps(tmp_path):
    eps = episodes(np.random.default_rng(0))
    info = datasets.save(tmp_path, eps, {"env": "x"})
    assert info["episodes"] == 5 and info["steps"] == sum(len(e["obs"]) for e in eps)
    data = datasets.load(tmp_path)
    assert data.returns.tolist() == [0, 1, 2, 3, 4]
    steps, owner, t = data.steps_of(np.array([3, 1]))
    assert torch.equal(data.obs_act[steps[owner == 0]][:, :3], torch.from_numpy(eps[3]["obs"]))
    assert t[owner == 1].tolist() == list(range(len(eps[1]["obs"])))


def test_same_content_same_hash(tmp_path):
    a = datasets.save(tmp_path / "a", episodes(np.random.default_rng(1)), {})
    b = datasets.save(tmp_path / "b", episodes(np.random.default_rng(1)), {})
    assert a["sha256"] == b["sha256"]


def test_a_changed_file_is_refused(tmp_path):
    datasets.save(tmp_path, episodes(np.random.default_rng(2)), {})
    info = json.loads((tmp_path / "dataset.json").read_text())
    info["sha256"] = "0" * 64
    (tmp_path / "dataset.json").write_text(json.dumps(info))
    with pytest.raises(ValueError, match="do not match"):
        datasets.load(tmp_path)


def test_predicted_returns_discount_per_step(tmp_path):
    datasets.save(tmp_path, episodes(np.random.default_rng(3)), {})
    data = datasets.load(tmp_path)

    class Ones(torch.nn.Module):
        def forward(self, x):
            return torch.ones(len(x))

    n = [int(data.offsets[i + 1] - data.offsets[i]) for i in range(data.n_episodes)]
    undiscounted = datasets.predicted_returns(Ones(), data, np.arange(data.n_episodes), None)
    assert undiscounted.tolist() == n
    discounted = datasets.predicted_returns(Ones(), data, np.array([0]), 0.5)
    assert float(discounted[0]) == pytest.approx(sum(0.5**k for k in range(n[0])))
