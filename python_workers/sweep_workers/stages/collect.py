"""`collect`: the offline dataset of one environment.

SB3 SAC trains on the true reward, and every episode it plays is kept with
its observations, actions and returns, so the dataset spans poor (early)
to good (late) behaviour. The same seed gives the same dataset.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import datasets
from ..checkpoint import run_sac
from ..envs import make_env
from ..params import Fraction, parse
from ..protocol_choices import ProtocolName, resolve
from ..protocol import Events, Job
from ..sac import SacParams, describe
from ..sac_backend import EpisodeLog, make_backend, monitored
from ..wrappers import TrajectoryRecorder


@dataclass
class CollectParams:
    """The data-collecting agent's SAC settings, under `sac:` as every
    method's are (so one `--set params.sac.…` reaches every job), plus the
    dataset's discount."""

    sac: SacParams = field(default_factory=SacParams)
    gamma_returns: Fraction = 0.99
    """Discount of the recorded discounted returns."""
    protocol: ProtocolName = ""
    """`paper`, `reference` or "": where the paper's text and the reference
    code differ, which every choice not set on its own follows
    (`protocol_choices.py`; "": each at its own default). No choice differs for the dataset's SAC, which neither the paper nor the reference code describes beyond "SB3 SAC"; accepted so one `--set params.protocol=…` reaches every job."""


def run(job: Job, events: Events) -> dict:
    params = resolve(parse(CollectParams, job.params), job.params, "collect")

    def build() -> dict:
        recorder = TrajectoryRecorder(make_env(job.env), gamma=params.gamma_returns)
        sac = make_backend(monitored(recorder), params.sac, seed=job.seed, device=job.device)
        logger = EpisodeLog(events, params.sac.total_steps, params.sac.total_episodes)
        return {"sac": sac, "loop": logger, "recorder": recorder}

    state = run_sac(job, events, build, params.sac.total_steps, params.sac.checkpoint_seconds)
    sac, recorder = state["sac"], state["recorder"]
    if not recorder.episodes:
        raise RuntimeError("no episode finished; raise sac.total_steps")
    info = datasets.save(job.artifacts, recorder.episodes, {"env": job.env, "seed": job.seed, "sac": describe(params.sac)})
    returns = np.array([e["return"] for e in recorder.episodes])
    return {
        "episodes": info["episodes"],
        "steps": info["steps"],
        "sha256": info["sha256"],
        "return_min": float(returns.min()),
        "return_max": float(returns.max()),
        "gradient_updates": sac.gradient_updates,
    }
