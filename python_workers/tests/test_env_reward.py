"""`env_reward` for real, tiny: it learns on every task and is deterministic."""

import json
from pathlib import Path

import pytest

from sweep_workers.__main__ import main as worker_main


def run(tmp_path: Path, env: str, seed: int, steps: int = 400, needs: dict | None = None, sac: dict | None = None, **params) -> list[dict]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    job = {
        "protocol": 1,
        "id": f"train.{env}.env_reward.s{seed}-test",
        "stage": "train",
        "env": env,
        "method": "env_reward",
        "seed": seed,
        "params": {"sac": {"total_steps": steps, "learning_starts": 200, "buffer_size": 5000, **(sac or {})}, **params},
        "threads": 1,
        "device": "cpu",
        "attempt": 1,
        "needs": needs or {},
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


def test_offline_it_trains_on_the_seed_r4_and_rbrl_train_on(tmp_path):
    # A job that needs a collect job is offline: seed 0 would replay the
    # dataset's own SAC run, so it runs on seed + eval_seed_offset like the
    # reward learners; online (no collect job) the seed is the job's.
    small = {"net_arch": [16, 16], "batch_size": 16}
    needs = {"collect": [{"id": "collect.x", "artifacts": str(tmp_path / "data")}]}
    offline = run(tmp_path / "offline", "inverted_double_pendulum", 0, steps=300, needs=needs, sac=small)
    online = run(tmp_path / "online", "inverted_double_pendulum", 0, steps=300, sac=small)
    assert episodes(offline) != episodes(online)
    assert offline[-1]["summary"]["seed"] == 1000 and online[-1]["summary"]["seed"] == 0
    seed_7 = run(tmp_path / "seed_7", "inverted_double_pendulum", 7, steps=300, sac=small)
    offline_7 = run(tmp_path / "offline_7", "inverted_double_pendulum", 0, steps=300, needs=needs, sac=small, eval_seed_offset=7)
    assert episodes(offline_7) == episodes(seed_7)
    assert offline_7[-1]["summary"]["policy_sha256"] == seed_7[-1]["summary"]["policy_sha256"]
