"""`python -m sweep_workers run <run_dir>/job.json`: run one job.

`python -m sweep_workers schema`: write every job kind's parameter schema
into `catalog.json` (see `schema.py`); run it after changing a params
dataclass.
"""

from __future__ import annotations

import importlib
import sys

USAGE = "usage: python -m sweep_workers run <run_dir>/job.json | schema"

PACKAGES = ["torch", "stable-baselines3", "gymnasium", "mujoco", "numpy", "dm-control"]


def main(argv: list[str]) -> int:
    if argv == ["schema"]:
        from pathlib import Path

        from .schema import write_into

        path = Path(__file__).parent / "catalog.json"
        print(f"{path}: {'updated' if write_into(path) else 'already up to date'}")
        return 0
    if len(argv) != 2 or argv[0] != "run":
        print(USAGE, file=sys.stderr)
        return 2
    # torch and NumPy first, so that run_job_file seeds them and pins their
    # threads before any work happens.
    import numpy  # noqa: F401
    import torch  # noqa: F401

    from .catalog import catalog, method_names, method_stages
    from .protocol import BadSpec, Events, Job, run_job_file

    def dispatch(job: Job, events: Events) -> dict:
        if job.method is None:
            if job.stage not in catalog()["stages"] or job.stage == "train":
                raise BadSpec(f"stage {job.stage!r} needs a method")
            return importlib.import_module(f".stages.{job.stage}", __package__).run(job, events)
        if job.method not in method_names():
            raise BadSpec(f"unknown method {job.method!r}; known: {', '.join(method_names())}")
        if job.stage not in method_stages(job.method):
            raise BadSpec(f"method {job.method!r} has no stage {job.stage!r}")
        module = importlib.import_module(f".methods.{job.method}", __package__)
        return module.run(job, events)

    from . import __version__

    worker = {"name": "sweep_workers", "version": __version__, "source_sha256": source_hash()}
    return run_job_file(argv[1], dispatch, PACKAGES, worker)


def source_hash() -> str:
    """SHA-256 over this package's files as this process loads them: the
    manifest's git commit is read when the sweep starts, and the code can
    change while a long sweep runs."""
    import hashlib
    from pathlib import Path

    root = Path(__file__).parent
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".json") and "__pycache__" not in p.parts):
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
