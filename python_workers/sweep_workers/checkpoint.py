"""Checkpoints, so that a stopped SAC run resumes where it stopped.

A checkpoint is one pickle of everything a run changes as it goes: the SAC
backend with its agent, environments and replay buffer, the loop with the
method's state (for online methods: reward models, teacher, labels,
schedule), and the global RNG states. It is taken between environment
steps, at a round's start (the last step's transition stored and trained
on, the next not begun), so a resumed run continues bit for bit
(`tests/test_checkpoint.py`). Beside it go the events written up to then;
the resumed attempt's `events.jsonl` starts with them (`protocol`).

When: every `every_seconds` of wall time, and when the worker is asked to
stop (SIGTERM: Ctrl-C locally; on Slurm the end-of-allocation warning,
preemption or requeue): at the next round start (up to `train_freq`
steps later) it saves and exits 85
("checkpointed, requeue me"). Stopping during a long reward update waits
for its end, so sweep's grace period may run out first; the periodic
checkpoint is then the one resumed from.

Layout: `artifacts/checkpoint/step-N/{state.pt, events.jsonl}` and
`artifacts/checkpoint/LATEST` naming the newest, written last (atomically),
so a kill during a save leaves the previous checkpoint in use.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import time
from typing import Callable

import numpy as np
import torch

from .sac_backend import train
from .protocol import Checkpointed, Events, Job, TemporaryFailure, latest_checkpoint


def _rng_states() -> dict:
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def _set_rng_states(s: dict) -> None:
    torch.set_rng_state(s["torch"])
    np.random.set_state(s["numpy"])
    random.setstate(s["python"])


def _fsync_write(path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


class Checkpoints:
    def __init__(self, job: Job, events: Events, every_seconds: float):
        self.job, self.events, self.every = job, events, every_seconds
        self.root = job.run_dir / "artifacts" / "checkpoint"
        self.stop_requested = False
        self.saved_at = self.started = time.monotonic()
        self.seconds_before = 0.0

    def load(self) -> dict | None:
        """The newest checkpoint's objects, RNG states restored; None if there is none."""
        path = latest_checkpoint(self.job)
        if path is None:
            return None
        try:
            saved = torch.load(path / "state.pt", weights_only=False)
        except Exception as e:
            # Its events were already restored: start over on a clean slate.
            shutil.rmtree(self.root, ignore_errors=True)
            raise TemporaryFailure(f"the checkpoint {path} cannot be loaded ({e}); removed it") from e
        _set_rng_states(saved["rng"])
        return saved["state"]

    def save(self, state: dict) -> None:
        began = time.monotonic()
        state["seconds"] = self.seconds_before + began - self.started
        step = state["sac"].steps
        name = f"step-{step}"
        target = self.root / name
        tmp = self.root / f".{name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        self.events._file.flush()
        _fsync_write(tmp / "events.jsonl", self.events.path.read_bytes())
        with open(tmp / "state.pt", "wb") as f:
            torch.save({"state": state, "rng": _rng_states(), "attempt": self.job.attempt}, f)
            f.flush()
            os.fsync(f.fileno())
        shutil.rmtree(target, ignore_errors=True)
        os.rename(tmp, target)
        _fsync_write(self.root / ".LATEST.tmp", name.encode())
        os.rename(self.root / ".LATEST.tmp", self.root / "LATEST")
        for old in self.root.iterdir():
            if old.is_dir() and old.name != name and old.name.startswith("step-"):
                shutil.rmtree(old, ignore_errors=True)
        self.saved_at = time.monotonic()
        self.events.emit("checkpoint", step=step, seconds=round(time.monotonic() - began, 3))

    def before_round(self, state: dict, first: bool) -> None:
        """At a round's start (the last step's transition stored and
        trained on, the next not begun): save when due or asked to stop."""
        # The first round of an attempt starts where the checkpoint was taken.
        if first:
            return
        due = self.every > 0 and time.monotonic() - self.saved_at >= self.every
        if self.stop_requested or due:
            self.save(state)
            if self.stop_requested:
                raise Checkpointed(f"at step {state['sac'].steps}")


def run_sac(job: Job, events: Events, build: Callable[[], dict], total_steps: int, every_seconds: float) -> dict:
    """Trains `state["sac"]` (a `SacBackend`) to `total_steps` with
    `state["loop"]`'s `after_step` and, if it has one, `after_round`
    (`sac_backend.train`), where `state = build()` — or, when the run has a
    checkpoint, the state saved in it. Returns the state, with `seconds`:
    training's wall time over all attempts.

    `build` must make every object the run changes; what it returns is what
    a checkpoint holds (shared references stay shared)."""
    checkpoints = Checkpoints(job, events, every_seconds)
    state = checkpoints.load()
    if state is None:
        state = build()
        state["seconds"] = 0.0
    else:
        events.emit("resumed", step=state["sac"].steps)
    sac, loop = state["sac"], state["loop"]
    checkpoints.seconds_before = state["seconds"]

    def on_term(signum, frame):
        checkpoints.stop_requested = True

    previous = signal.signal(signal.SIGTERM, on_term)
    started = checkpoints.started = time.monotonic()
    try:
        train(
            sac,
            total_steps,
            loop.after_step,
            getattr(loop, "after_round", None),
            lambda first: checkpoints.before_round(state, first),
        )
    finally:
        signal.signal(signal.SIGTERM, previous)
    state["seconds"] = checkpoints.seconds_before + time.monotonic() - started
    # Finished: a checkpoint (a replay buffer's worth of disk) has no use.
    shutil.rmtree(checkpoints.root, ignore_errors=True)
    return state
