"""`env_reward`: SAC on the environment's true reward.

The upper baseline every reward-learning method is compared with: the same
SAC, the same environment seed, but the reward the environment gives. In
the offline setting (a job that needs a `collect` job) that seed is the
job's seed plus `eval_seed_offset`, as R4's and RbRL's SAC runs
(`offline.py`): seed 0 of the collect job is the dataset's own SAC run.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..checkpoint import run_sac
from ..envs import make_env
from ..params import parse
from ..protocol_choices import ProtocolName, resolve
from ..protocol import Job, Events
from ..sac import EpisodeLogger, SacParams, describe, make_sac, parameters_sha256


@dataclass
class EnvRewardParams(SacParams):
    eval_seed_offset: int = 1000
    """Where the job needs a `collect` job (the offline setting), SAC runs on
    env/agent seed `seed + eval_seed_offset`, the seed R4 and RbRL train
    on (`OfflineParams.eval_seed_offset`), unseen by the dataset; online,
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
        model = make_sac(make_env(job.env), params, seed=seed, device=job.device)
        return {"agent": model, "callback": EpisodeLogger(events, params.total_steps, params.total_episodes)}

    state = run_sac(job, events, build, params.total_steps, params.checkpoint_seconds)
    model, logger, seconds = state["agent"], state["callback"], state["seconds"]
    last = logger.returns[-10:]
    return {
        "episodes": logger.episodes,
        "steps": int(model.num_timesteps),
        "gradient_updates": int(model._n_updates),
        "policy_sha256": parameters_sha256(model),
        "seconds": seconds,
        "steps_per_second": model.num_timesteps / seconds if seconds > 0 else None,
        "mean_return_last_10": sum(last) / len(last) if last else None,
        "seed": seed,
        "sac": describe(params),
    }
