"""`env_reward`: SAC on the environment's true reward.

The upper baseline every reward-learning method is compared with: the same
SAC, the same environment seed, but the reward the environment gives. In
the offline setting (a job that needs a `collect` job) that seed is the
job's seed plus `eval_seed_offset`, as R4's and RbRL's SAC runs
(`offline.py`): seed 0 of the collect job is the dataset's own SAC run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..checkpoint import run_sac
from ..envs import make_env
from ..params import parse
from ..protocol_choices import ProtocolName, resolve
from ..protocol import Job, Events
from ..sac import SacParams, describe
from ..sac_backend import EpisodeLog, make_backend


@dataclass
class EnvRewardParams:
    """SAC's settings under `sac:`, as every method's are (so one `--set
    params.sac.…` reaches every job), plus where its seed comes from."""

    sac: SacParams = field(default_factory=SacParams)
    eval_seed_offset: int = 1000
    """Where the job needs a `collect` job (the offline setting), SAC runs on
    env/agent seed `seed + eval_seed_offset`, the seed R4 and RbRL train
    on (their `eval_seed_offset`), unseen by the dataset; online,
    the job's own seed."""
    protocol: ProtocolName = ""
    """`paper`, `reference` or "": where the paper's text and the reference
    code differ, which every choice not set on its own follows
    (`protocol_choices.py`; "": each at its own default). Offline, the initial temperature follows it as R4's and RbRL's SAC does."""


def run(job: Job, events: Events) -> dict:
    offline = bool(job.needs.get("collect"))
    params = resolve(parse(EnvRewardParams, job.params), job.params, "env_reward/offline" if offline else "env_reward/online")
    seed = job.seed + params.eval_seed_offset if offline else job.seed

    def build() -> dict:
        sac = make_backend(make_env(job.env), params.sac, seed=seed, device=job.device)
        return {"sac": sac, "loop": EpisodeLog(events, params.sac.total_steps, params.sac.total_episodes)}

    state = run_sac(job, events, build, params.sac.total_steps, params.sac.checkpoint_seconds)
    sac, logger, seconds = state["sac"], state["loop"], state["seconds"]
    last = logger.returns[-10:]
    return {
        "episodes": logger.episodes,
        "steps": sac.steps,
        "gradient_updates": sac.gradient_updates,
        "policy_sha256": sac.parameters_sha256(),
        "seconds": seconds,
        "steps_per_second": sac.steps / seconds if seconds > 0 else None,
        "mean_return_last_10": sum(last) / len(last) if last else None,
        "seed": seed,
        "sac": describe(params.sac),
    }
