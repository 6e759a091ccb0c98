"""Checkpoint and resume with real SAC: a run stopped part-way (the stop
request a SIGTERM makes) and resumed from its checkpoint ends with the same
parameters and the same per-episode returns as the run that was never
stopped, and its events read as one run — with either SAC backend (the
lean one on env_reward and on PEBBLE, whose state-entropy pre-training,
critic reset and extra updates fall before the stop)."""

import json
import shutil
from pathlib import Path

import pytest

from sweep_workers import checkpoint
from sweep_workers.__main__ import main as worker_main

SAC = {"total_steps": 1300, "learning_starts": 200, "buffer_size": 5000, "net_arch": [32, 32], "batch_size": 32}
LEAN = {**SAC, "backend": "lean"}
# name -> (method, env, params)
JOBS = {
    "env_reward": ("env_reward", "inverted_double_pendulum", {"sac": SAC}),
    # Online: the stop falls between two of three feedback queries.
    "r4_online": (
        "r4_online",
        "walker_stand",
        {
            "sac": SAC,
            "segment": 20,
            "schedule": {"intervals": [400, 400], "per_query": 6, "budget": 18},
            "max_updates": 10,
            "normalize_reward": True,
        },
    ),
    # Its learner asks the teacher for the current classes through a
    # callable, which a checkpoint must pickle (a lambda once made every
    # online RbRL checkpoint fail).
    "rbrl_online": (
        "rbrl_online",
        "walker_stand",
        {
            "sac": {**SAC, "total_steps": 2000},
            "unsupervised_steps": 0,
            "reset_critic": False,
            "segment": 20,
            "schedule": {"first": 400, "interval": 400, "per_query": 6, "budget": 18},
            "train": {"epochs": 5},
            "reward_net": {"hidden": [32]},
        },
    ),
    "env_reward-lean": ("env_reward", "inverted_double_pendulum", {"sac": LEAN}),
    "env_reward-lean-bf16": ("env_reward", "inverted_double_pendulum", {"sac": {**LEAN, "precision": "bf16"}}),
    "env_reward-lean-onednn": ("env_reward", "inverted_double_pendulum", {"sac": {**LEAN, "matmul": "onednn"}}),
    # State entropy from step 200; queries once the first 1000-step episode
    # is in, at 1000 (then the critic reset and its 20 updates), 1400, 1800.
    "pebble-lean": (
        "pebble",
        "walker_stand",
        {
            "sac": {**LEAN, "total_steps": 2000},
            "unsupervised_steps": 300,
            "reset_updates": 20,
            "segment": 20,
            "schedule": {"interval": 400, "per_query": 6, "budget": 18},
            "train": {"epochs": 5},
            "reward_net": {"hidden": [32, 32, 32]},
        },
    ),
}


# Where a run is stopped: between two queries (at 1000 and 1400), after PEBBLE's reset.
STOP = {"pebble-lean": 1300, "rbrl_online": 1300}


def attempt(run_dir: Path, name: str, number: int) -> int:
    method, env, params = JOBS[name]
    job = {
        "protocol": 1,
        "id": f"train.{env}.{method}.s0-test",
        "stage": "train",
        "env": env,
        "method": method,
        "seed": 0,
        "params": params,
        "threads": 1,
        "device": "cpu",
        "attempt": number,
    }
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "artifacts").mkdir(exist_ok=True)
    (run_dir / "job.json").write_text(json.dumps(job))
    return worker_main(["run", str(run_dir / "job.json")])


def events(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


def stop_at(monkeypatch, step: int) -> None:
    """What the SIGTERM handler does, at a chosen step."""
    original = checkpoint.Checkpoints.before_round

    def patched(self, state, first):
        if state["sac"].steps >= step:
            self.stop_requested = True
        original(self, state, first)

    monkeypatch.setattr(checkpoint.Checkpoints, "before_round", patched)


@pytest.mark.parametrize("name", list(JOBS))
def test_a_resumed_run_ends_as_the_uninterrupted_one(tmp_path, monkeypatch, name):
    method, stop = JOBS[name][0], STOP.get(name, 700)
    assert attempt(tmp_path / "whole", name, 1) == 0
    whole = events(tmp_path / "whole")

    run = tmp_path / "stopped"
    with monkeypatch.context() as m:
        stop_at(m, stop)
        assert attempt(run, name, 1) == 85
    assert (run / "artifacts/checkpoint/LATEST").read_text() == f"step-{stop}"
    # What sweep's runner does between attempts: the old events move aside.
    (run / "attempts/1").mkdir(parents=True)
    shutil.move(run / "events.jsonl", run / "attempts/1/events.jsonl")
    assert attempt(run, name, 2) == 0
    resumed = events(run)

    def episodes(evs):
        return [(e["step"], e["env_return"], e.get("learned_return"), e.get("feedback")) for e in evs if e["event"] == "episode"]

    assert episodes(resumed) == episodes(whole) and len(episodes(whole)) >= 1
    done_whole, done_resumed = whole[-1]["summary"], resumed[-1]["summary"]
    assert done_resumed["policy_sha256"] == done_whole["policy_sha256"]
    assert done_resumed["gradient_updates"] == done_whole["gradient_updates"]
    kinds = [e["event"] for e in resumed]
    # Attempt 1's events up to the checkpoint, then attempt 2's start and `resumed`.
    assert kinds.count("start") == 2 and kinds.count("resumed") == 1 and kinds.count("done") == 1
    assert [e.get("step") for e in resumed if e["event"] == "resumed"] == [stop]
    if method != "env_reward":
        assert [e["step"] for e in resumed if e["event"] == "query"] == [e["step"] for e in whole if e["event"] == "query"]
        assert done_resumed["tac"] == done_whole["tac"]
    if method == "pebble":
        assert [e["step"] for e in whole if e["event"] == "query"] == [1000, 1400, 1800]
        assert done_whole["gradient_updates"] == 1800 + 20  # the reset's extra updates
    # A finished run keeps no checkpoint.
    assert not (run / "artifacts/checkpoint").exists()


def test_an_unreadable_checkpoint_is_removed_and_reported_as_temporary(tmp_path):
    run = tmp_path / "r"
    (run / "artifacts/checkpoint/step-5").mkdir(parents=True)
    (run / "artifacts/checkpoint/step-5/state.pt").write_bytes(b"not a pickle")
    (run / "artifacts/checkpoint/LATEST").write_text("step-5")
    assert attempt(run, "env_reward", 2) == 75
    assert not (run / "artifacts/checkpoint").exists()


def test_a_checkpoint_whose_state_is_gone_is_none_and_the_run_starts_over(tmp_path):
    """Its events stay out of the run and no retry is spent: the attempt
    runs from step 0 and succeeds."""
    run = tmp_path / "r"
    (run / "artifacts/checkpoint/step-5").mkdir(parents=True)
    planted = {"event": "episode", "step": 5, "episode": 1, "length": 5, "env_return": -12345.0}
    (run / "artifacts/checkpoint/step-5/events.jsonl").write_text(json.dumps(planted) + "\n")
    (run / "artifacts/checkpoint/LATEST").write_text("step-5")
    assert attempt(run, "env_reward", 2) == 0
    got = events(run)
    assert all(e.get("env_return") != -12345.0 for e in got)
    assert not any(e["event"] == "resumed" for e in got)
    assert next(e for e in got if e["event"] == "episode")["step"] > 5


@pytest.mark.parametrize("optimize_memory_usage", [False, True])
def test_a_replay_buffer_is_pickled_without_its_unused_capacity(optimize_memory_usage):
    """A buffer of 100,000 transitions holding 50 pickles to a few KB, not
    the ~10 MB of its preallocated arrays, and unpickles equal to itself
    element for element: every array, `pos` and `full`."""
    import pickle

    import numpy as np
    from gymnasium import spaces

    from sweep_workers.replay import CompactReplayBuffer, OnlineReplayBuffer

    obs_space = spaces.Box(-1.0, 1.0, (11,), np.float32)
    act_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    for cls in (CompactReplayBuffer, OnlineReplayBuffer):
        buf = cls(
            100_000,
            obs_space,
            act_space,
            device="cpu",
            optimize_memory_usage=optimize_memory_usage,
            # SB3 refuses timeouts with optimize_memory_usage.
            handle_timeout_termination=not optimize_memory_usage,
        )
        rng = np.random.default_rng(0)
        for _ in range(50):
            obs, nxt = rng.random((1, 11), dtype=np.float32), rng.random((1, 11), dtype=np.float32)
            buf.add(obs, nxt, rng.random((1, 3), dtype=np.float32), rng.random(1), np.array([False]), [{}])
        data = pickle.dumps(buf)
        # 51 rows of 11 + 11 + 3 + 1 + 1 + 1 float32s: about 6 KB.
        assert len(data) < 20_000, len(data)
        back = pickle.loads(data)
        assert (back.pos, back.full, back.buffer_size) == (buf.pos, buf.full, buf.buffer_size)
        for name in CompactReplayBuffer._ARRAYS:
            a, b = getattr(buf, name, None), getattr(back, name, None)
            if a is None:
                assert b is None
                continue
            assert a.shape == b.shape and a.dtype == b.dtype, name
            assert np.array_equal(a, b), name
        # The last transition's next observation, where optimize_memory_usage keeps it.
        inds = np.array([49])
        assert np.array_equal(buf._get_samples(inds).next_observations, back._get_samples(inds).next_observations)
