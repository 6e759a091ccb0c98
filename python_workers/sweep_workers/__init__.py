"""The Python workers of sweep.

`python -m sweep_workers run <run_dir>/job.json` runs one job: it reads the
job spec, seeds every RNG, sets the thread count, runs the method named in
the spec and writes events to `events.jsonl` (see PROTOCOL.md). The helper
`sweep_workers.protocol` is plain standard library, so users' own worker
scripts can import it without torch.
"""

__version__ = "0.1.0"
