"""`env_reward`: SAC on the environment's true reward.

The upper baseline every reward-learning method is compared with: the same
SAC, the same environment seed, but the reward the environment gives.
"""

from __future__ import annotations

import time

from ..envs import make_env
from ..params import parse
from ..protocol import Job, Events
from ..sac import EpisodeLogger, SacParams, describe, make_sac


def run(job: Job, events: Events) -> dict:
    params = parse(SacParams, job.params)
    env = make_env(job.env)
    model = make_sac(env, params, seed=job.seed, device=job.device)
    logger = EpisodeLogger(events, params.total_steps, params.total_episodes)
    started = time.monotonic()
    model.learn(total_timesteps=params.total_steps, callback=logger)
    seconds = time.monotonic() - started
    last = logger.returns[-10:]
    return {
        "episodes": logger.episodes,
        "steps": int(model.num_timesteps),
        "gradient_updates": int(model._n_updates),
        "seconds": seconds,
        "steps_per_second": model.num_timesteps / seconds if seconds > 0 else None,
        "mean_return_last_10": sum(last) / len(last) if last else None,
        "sac": describe(params),
    }
