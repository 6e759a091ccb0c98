"""The share of an online step spent in the reward ensemble's per-step
inference, measured inside real runs, one job at a time.

    sweep plan experiments/online-mini.yaml --json --only method=pebble ... \
      | OMP_NUM_THREADS=1 PYTHONPATH=python_workers "$(sweep setup)" python_workers/benches/reward_inference.py

reads `sweep plan --json` on stdin and runs each planned job in this
process (the worker's own `run`, one thread), with two clocks added:

- inference: the ensemble's forward pass the agent is rewarded with at
  every env step (`Scaled.__call__`, inside `LearnedReward.step`);
- wrapper: all of `LearnedReward.step` but the environment step under it
  (the inference, building the network input and converting the result).

Both are summed over the steps after `learning_starts` and reported as a
share of the wall time of those steps (the step's SAC update, its share of
queries, reward learning and relabelling included), and per step.
`orchestrator/benches/online.sh` (INFERENCE=1) plans and runs it.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

from stable_baselines3.common.monitor import Monitor

from sweep_workers.__main__ import main as worker_main
from sweep_workers.reward_models import Scaled
from sweep_workers.sac import SacParams
from sweep_workers.wrappers import LearnedReward


class Clocks:
    """Seconds per part, counted only once `learning_starts` steps are taken."""

    def __init__(self, learning_starts: int):
        self.learning_starts = learning_starts
        self.steps = 0
        self.started: float | None = None
        self.inference = self.wrapper = 0.0

    @property
    def counting(self) -> bool:
        return self.steps > self.learning_starts


def instrument() -> list[Clocks]:
    """Wraps the per-step reward path with clocks, once per process; the
    wrapped functions are called unchanged, so the run is the one the
    worker makes. Returns the slot the current job's `Clocks` goes in."""
    current: list[Clocks] = []
    scaled_call, reward_step, monitor_step = Scaled.__call__, LearnedReward.step, Monitor.step
    inner = [0.0]

    def timed_scaled(self, *args, **kwargs):
        started = time.perf_counter()
        out = scaled_call(self, *args, **kwargs)
        if current[0].counting:
            current[0].inference += time.perf_counter() - started
        return out

    def timed_monitor(self, action):
        started = time.perf_counter()
        out = monitor_step(self, action)
        inner[0] = time.perf_counter() - started
        return out

    def timed_reward(self, action):
        clocks = current[0]
        clocks.steps += 1
        if clocks.steps == clocks.learning_starts + 1:
            clocks.started = time.perf_counter()
        started = time.perf_counter()
        out = reward_step(self, action)
        if clocks.counting:
            clocks.wrapper += time.perf_counter() - started - inner[0]
        return out

    Scaled.__call__ = timed_scaled
    LearnedReward.step = timed_reward
    Monitor.step = timed_monitor
    return current


def run(job: dict, root: Path, current: list[Clocks]) -> dict:
    clocks = Clocks(int(job["params"].get("sac", {}).get("learning_starts", SacParams().learning_starts)))
    current[:] = [clocks]
    run_dir = root / job["id"]
    (run_dir / "artifacts").mkdir(parents=True)
    spec = {
        "protocol": 1,
        "id": job["id"],
        "experiment": "reward-inference-bench",
        "stage": job["stage"],
        "env": job["env"],
        "method": job["method"],
        "seed": job["seed"],
        "params": job["params"],
        "threads": 1,
        "device": "cpu",
        "attempt": 1,
    }
    (run_dir / "job.json").write_text(json.dumps(spec))
    assert worker_main(["run", str(run_dir / "job.json")]) == 0, f"{job['id']} failed"
    ended = time.perf_counter()
    events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    summary = events[-1]["summary"]
    window = ended - clocks.started
    steps = clocks.steps - clocks.learning_starts
    return {
        "method": job["method"],
        "env": job["env"],
        "steps": steps,
        "window_s": window,
        "feedback_s": sum((summary.get("seconds_by_part") or {}).values()),
        "inference_s": clocks.inference,
        "wrapper_s": clocks.wrapper,
        "us_per_step": 1e6 * window / steps,
        "inference_us": 1e6 * clocks.inference / steps,
        "inference_share": clocks.inference / window,
        "wrapper_share": clocks.wrapper / window,
    }


def main() -> None:
    if os.environ.get("OMP_NUM_THREADS") != "1":
        sys.exit("set OMP_NUM_THREADS=1: one pinned thread per job, as sweep runs it")
    plan = json.load(sys.stdin)
    jobs = [j for j in plan["jobs"] if j["method"] and j["method"] != "env_reward"]
    current = instrument()
    with tempfile.TemporaryDirectory() as root:
        for job in jobs:
            r = run(job, Path(root), current)
            print(json.dumps(r), flush=True)
            print(
                f"{r['method']:<12} {r['env']:<14} {r['steps']:>6} steps after learning_starts: "
                f"{r['us_per_step']:8.0f} µs/step, inference {r['inference_us']:6.0f} µs "
                f"({100 * r['inference_share']:.1f}%), reward wrapper {100 * r['wrapper_share']:.1f}%, "
                f"feedback {r['feedback_s']:.1f} s",
                file=sys.stderr,
                flush=True,
            )


if __name__ == "__main__":
    main()
