"""The worker helper against PROTOCOL.md: job loading, events, exit codes."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from sweep_workers.protocol import (
    EXIT_BAD_SPEC,
    EXIT_OK,
    EXIT_TEMPFAIL,
    BadSpec,
    Events,
    Job,
    TemporaryFailure,
    run_job_file,
)


def write_job(tmp_path: Path, **over) -> Path:
    job = {
        "protocol": 1,
        "id": "train.a.m.s3-0123456789",
        "experiment": "t",
        "stage": "train",
        "env": "a",
        "method": "m",
        "seed": 3,
        "params": {"x": 1},
        "threads": 1,
        "device": "cpu",
        "attempt": 1,
        "needs": {"collect": [{"id": "collect.a-1", "dir": "../collect.a-1", "artifacts": "../collect.a-1/artifacts"}]},
        "paths": {"events": "events.jsonl", "artifacts": "artifacts"},
    }
    job.update(over)
    path = tmp_path / "job.json"
    path.write_text(json.dumps(job))
    return path


def events_of(tmp_path: Path) -> list[dict]:
    return [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]


def test_job_load_resolves_needed_artifacts(tmp_path):
    job = Job.load(write_job(tmp_path))
    assert job.seed == 3 and job.params == {"x": 1}
    assert job.needed_artifacts("collect") == [(tmp_path.parent / "collect.a-1" / "artifacts").resolve()]
    assert job.artifacts == tmp_path / "artifacts"


def test_wrong_protocol_is_a_bad_spec(tmp_path):
    with pytest.raises(BadSpec, match="protocol 7"):
        Job.load(write_job(tmp_path, protocol=7))


def test_missing_field_is_a_bad_spec(tmp_path):
    path = write_job(tmp_path)
    raw = json.loads(path.read_text())
    del raw["seed"]
    path.write_text(json.dumps(raw))
    with pytest.raises(BadSpec, match="seed"):
        Job.load(path)


def test_run_emits_start_and_done_around_main(tmp_path):
    def main(job, events):
        events.emit("episode", step=10, episode=1, env_return=1.5, length=10)
        return {"ok": True}

    assert run_job_file(str(write_job(tmp_path)), main, ["pytest"]) == EXIT_OK
    evs = events_of(tmp_path)
    assert [e["event"] for e in evs] == ["start", "episode", "done"]
    assert evs[0]["protocol"] == 1 and evs[0]["seed"] == 3 and evs[0]["packages"]["pytest"]
    assert evs[-1]["summary"] == {"ok": True}
    assert all(isinstance(e["t"], float) for e in evs)


@pytest.mark.parametrize(
    "error, code", [(BadSpec("no"), EXIT_BAD_SPEC), (TemporaryFailure("later"), EXIT_TEMPFAIL), (RuntimeError("x"), 1)]
)
def test_failures_map_to_exit_codes_and_write_no_done(tmp_path, error, code):
    def main(job, events):
        raise error

    assert run_job_file(str(write_job(tmp_path)), main, []) == code
    assert "done" not in [e["event"] for e in events_of(tmp_path)]


def test_progress_is_throttled_but_keeps_the_last_step(tmp_path):
    ev = Events(tmp_path / "events.jsonl")
    for step in range(1, 1001):
        ev.progress(step, total=1000, every=60)
    ev.close()
    steps = [e["step"] for e in events_of(tmp_path)]
    assert steps == [1, 1000]


def test_events_refuse_nan(tmp_path):
    ev = Events(tmp_path / "events.jsonl")
    with pytest.raises(ValueError):
        ev.emit("metric", value=float("nan"))


def test_a_users_script_speaks_the_protocol(tmp_path):
    script = tmp_path / "my_worker.py"
    script.write_text(
        textwrap.dedent(
            """
            from sweep_workers.protocol import run_main

            def main(job, events):
                events.metric("answer", 42.0)
                return {"seed": job.seed}

            run_main(main)
            """
        )
    )
    job = write_job(tmp_path)
    env = {"PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.run([sys.executable, str(script), str(job)], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert events_of(tmp_path)[-1]["summary"] == {"seed": 3}
