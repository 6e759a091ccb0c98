"""The worker side of sweep's worker protocol (version 1; see PROTOCOL.md).

Standard library only, so any script can speak the protocol:

    from sweep_workers.protocol import Job, Events, BadSpec, run_main

    def main(job: Job, events: Events) -> dict:
        for step in range(job.params.get("steps", 10)):
            events.progress(step + 1, total=10)
        return {"answer": 42}          # becomes the `done` event's summary

    if __name__ == "__main__":
        run_main(main)

`run_main` reads `job.json` from argv, opens the event log, sets the thread
count, seeds Python's RNG (and NumPy's and torch's when they are imported),
emits `start`, runs `main`, emits `done` and exits with the protocol's codes.
"""

from __future__ import annotations

import json
import os
import platform
import random
import socket
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

PROTOCOL = 1

EXIT_OK = 0
EXIT_BAD_SPEC = 2  # the job spec is wrong; sweep never retries it
EXIT_TEMPFAIL = 75  # a temporary failure; sweep retries it
EXIT_REQUEUE = 85  # checkpointed on a pre-end signal; requeue without spending retries


class BadSpec(Exception):
    """The job spec cannot be run as given (unknown parameter, wrong type)."""


class TemporaryFailure(Exception):
    """Worth retrying as is (a busy file system, a lost license server)."""


class Checkpointed(Exception):
    """Stopped after saving a checkpoint; the next attempt resumes from it."""


def latest_checkpoint(job: "Job") -> Path | None:
    """The directory of the run's newest complete checkpoint, if any:
    `artifacts/checkpoint/LATEST` names it, and is written last. One whose
    state is gone (a scratch purge, or a copy of the store that kept only
    small files, as a machine move here did) is none: the run starts over
    in this attempt, without the events that went with it."""
    root = job.run_dir / "artifacts" / "checkpoint"
    try:
        name = (root / "LATEST").read_text().strip()
    except OSError:
        return None
    return root / name if name and (root / name / "state.pt").is_file() else None


def restore_events(job: "Job", events: "Events") -> None:
    """A resumed run's events read as one run: the events the interrupted
    attempt had written up to its checkpoint come first."""
    checkpoint = latest_checkpoint(job)
    if checkpoint is not None and (checkpoint / "events.jsonl").exists():
        events._file.write((checkpoint / "events.jsonl").read_text(encoding="utf-8"))
        events._file.flush()


@dataclass
class Job:
    """The content of `job.json`. Relative paths are relative to `run_dir`."""

    path: Path
    id: str
    experiment: str
    stage: str
    env: str | None
    method: str | None
    seed: int
    params: dict[str, Any]
    threads: int
    device: str
    attempt: int
    needs: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def run_dir(self) -> Path:
        return self.path.parent

    @property
    def artifacts(self) -> Path:
        return self.run_dir / self.raw.get("paths", {}).get("artifacts", "artifacts")

    def needed_artifacts(self, stage: str) -> list[Path]:
        """The artifact folders of the jobs of `stage` this job needs."""
        return [(self.run_dir / n["artifacts"]).resolve() for n in self.needs.get(stage, [])]

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Job":
        path = Path(path).resolve()
        try:
            raw = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise BadSpec(f"cannot read {path}: {e}") from e
        if raw.get("protocol") != PROTOCOL:
            raise BadSpec(f"{path}: protocol {raw.get('protocol')!r}; this worker speaks {PROTOCOL}")
        try:
            return cls(
                path=path,
                id=str(raw["id"]),
                experiment=str(raw.get("experiment", "")),
                stage=str(raw["stage"]),
                env=raw.get("env"),
                method=raw.get("method"),
                seed=int(raw["seed"]),
                params=dict(raw.get("params") or {}),
                threads=int(raw.get("threads", 1)),
                device=str(raw.get("device", "cpu")),
                attempt=int(raw.get("attempt", 1)),
                needs=dict(raw.get("needs") or {}),
                raw=raw,
            )
        except (KeyError, TypeError, ValueError) as e:
            raise BadSpec(f"{path}: missing or invalid field: {e}") from e


class Events:
    """Appends one JSON object per line to the run's `events.jsonl`.

    Each line is written whole and flushed, so sweep, tailing the file,
    never sees half an event. `done` is also fsynced: it is what makes a
    run count as finished.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._file = open(self.path, "a", encoding="utf-8")
        self._last_progress = 0.0

    def emit(self, event: str, durable: bool = False, **fields: Any) -> None:
        record = {"event": event, "t": time.time(), **fields}
        self._file.write(json.dumps(record, allow_nan=False, default=_jsonable) + "\n")
        self._file.flush()
        if durable:
            os.fsync(self._file.fileno())

    def progress(self, step: int, total: int | None = None, every: float = 1.0) -> None:
        """At most one `progress` event per `every` seconds (and the last step)."""
        now = time.monotonic()
        if now - self._last_progress >= every or (total is not None and step >= total):
            self._last_progress = now
            self.emit("progress", step=int(step), total=None if total is None else int(total))

    def metric(self, name: str, value: float, step: int | None = None) -> None:
        self.emit("metric", name=name, value=float(value), step=step)

    def close(self) -> None:
        self._file.close()

    # Checkpoints pickle the objects that hold an Events; the file handle
    # is reopened (appending) when they are loaded.
    def __getstate__(self) -> dict:
        return {"path": self.path}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["path"])


def _jsonable(value: Any) -> Any:
    # NumPy scalars and arrays, without importing NumPy here.
    if hasattr(value, "item") and callable(value.item) and getattr(value, "ndim", 1) == 0:
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def set_threads(n: int) -> None:
    """Pins every thread pool a worker may use to `n` threads.

    sweep also sets OMP_NUM_THREADS and MKL_NUM_THREADS; torch reads those
    only at import, so set its pools explicitly as well.
    """
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(n)
    if "torch" in sys.modules:
        import torch

        torch.set_num_threads(n)
        try:
            torch.set_num_interop_threads(n)
        except RuntimeError:
            pass  # only settable before torch's first parallel work


def seed_everything(seed: int, device: str = "cpu") -> None:
    """Seeds Python, NumPy and torch; on CUDA also asks for deterministic kernels."""
    random.seed(seed)
    if "numpy" in sys.modules:
        import numpy as np

        np.random.seed(seed % 2**32)
    if "torch" in sys.modules:
        import torch

        torch.manual_seed(seed)
        if device.startswith("cuda"):
            torch.cuda.manual_seed_all(seed)
            torch.backends.cudnn.benchmark = False
            torch.backends.cudnn.deterministic = True
            torch.use_deterministic_algorithms(True)


def package_versions(names: list[str]) -> dict[str, str | None]:
    from importlib import metadata

    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def run_main(main: Callable[[Job, Events], dict | None], packages: list[str] | None = None) -> None:
    """Runs `main(job, events)` under the protocol and exits with its code.

    `packages` are distribution names whose versions go into the `start`
    event (and from there into the run's manifest).
    """
    if len(sys.argv) < 2:
        print("usage: WORKER <run_dir>/job.json", file=sys.stderr)
        sys.exit(EXIT_BAD_SPEC)
    sys.exit(run_job_file(sys.argv[-1], main, packages or []))


def run_job_file(
    path: str,
    main: Callable[[Job, Events], dict | None],
    packages: list[str],
    worker: dict[str, str] | None = None,
) -> int:
    try:
        job = Job.load(path)
    except BadSpec as e:
        print(f"bad job spec: {e}", file=sys.stderr)
        return EXIT_BAD_SPEC
    events = Events(job.run_dir / job.raw.get("paths", {}).get("events", "events.jsonl"))
    restore_events(job, events)
    set_threads(job.threads)
    seed_everything(job.seed, job.device)
    events.emit(
        "start",
        protocol=PROTOCOL,
        job=job.id,
        attempt=job.attempt,
        seed=job.seed,
        threads=job.threads,
        device=job.device,
        python=platform.python_version(),
        implementation=platform.python_implementation(),
        platform=platform.platform(),
        host=socket.gethostname(),
        pid=os.getpid(),
        packages=package_versions(packages),
        worker=worker or {"name": Path(sys.argv[0]).name},
    )
    started = time.monotonic()
    try:
        summary = main(job, events) or {}
    except BadSpec as e:
        print(f"bad job spec: {e}", file=sys.stderr)
        return EXIT_BAD_SPEC
    except TemporaryFailure as e:
        print(f"temporary failure: {e}", file=sys.stderr)
        return EXIT_TEMPFAIL
    except Checkpointed as e:
        print(f"checkpointed: {e}", file=sys.stderr)
        events.close()
        return EXIT_REQUEUE
    except Exception:
        traceback.print_exc()
        return 1
    events.emit("done", durable=True, seconds=time.monotonic() - started, summary=summary)
    events.close()
    return EXIT_OK
