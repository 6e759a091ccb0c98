"""`env_reward` for real, tiny: it learns on every task and is deterministic."""

import json
from pathlib import Path

import pytest

from sweep_workers.__main__ import main as worker_main


def run(tmp_path: Path, env: str, seed: int, steps: int = 400) -> list[dict]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    job = {
        "protocol": 1,
        "id": f"train.{env}.env_reward.s{seed}-test",
        "stage": "train",
        "env": env,
        "method": "env_reward",
        "seed": seed,
        "params": {"total_steps": steps, "learning_starts": 200, "buffer_size": 5000},
        "threads": 1,
        "device": "cpu",
        "attempt": 1,
    }
    (tmp_path / "job.json").write_text(json.dumps(job))
    assert worker_main(["run", str(tmp_path / "job.json")]) == 0
    return [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]


def episodes(events):
    return [(e["step"], e["env_return"], e["length"]) for e in events if e["event"] == "episode"]


def test_same_seed_same_run_different_seed_different_run(tmp_path):
    a = run(tmp_path / "a", "inverted_double_pendulum", 1)
    b = run(tmp_path / "b", "inverted_double_pendulum", 1)
    c = run(tmp_path / "c", "inverted_double_pendulum", 2)
    assert episodes(a) and episodes(a) == episodes(b)
    assert episodes(a) != episodes(c)
    assert a[0]["worker"]["source_sha256"] == b[0]["worker"]["source_sha256"]
    assert len(a[0]["worker"]["source_sha256"]) == 64
    done = a[-1]
    assert done["event"] == "done" and done["summary"]["gradient_updates"] == 200


@pytest.mark.parametrize("env", ["half_cheetah", "hopper"])
def test_other_tasks_run(tmp_path, env):
    events = run(tmp_path, env, 0, steps=300)
    assert events[-1]["summary"]["steps"] == 300
