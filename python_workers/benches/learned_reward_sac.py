"""SAC with a learned reward vs SAC on the true reward: env steps per second
over the same number of steps, settings and seed, one thread.

    PYTHONPATH=python_workers "$(sweep setup)" python_workers/benches/learned_reward_sac.py [STEPS]

Target: the learned-reward run within 5% of the true-reward run. The
learned reward is the paper's Large model (1 hidden layer of 100), freshly
initialized: its cost per step does not depend on what it learned.
"""

import sys
import time

import torch
from stable_baselines3.common.monitor import Monitor

from sweep_workers.envs import make_env
from sweep_workers.reward_models import make_reward_model
from sweep_workers.sac import SacParams, make_sac
from sweep_workers.wrappers import LearnedReward

torch.set_num_threads(1)
steps = int(sys.argv[1]) if len(sys.argv) > 1 else 3000
params = SacParams(total_steps=steps, learning_starts=1000, buffer_size=100_000)


def rate(env) -> float:
    agent = make_sac(env, params, seed=0, device="cpu")
    started = time.perf_counter()
    agent.learn(total_timesteps=steps)
    return steps / (time.perf_counter() - started)


true_env = Monitor(make_env("reacher"))
obs_act = true_env.observation_space.shape[0] + true_env.action_space.shape[0]
rates = {}
for name, env in [
    ("true reward", true_env),
    ("learned reward", LearnedReward(Monitor(make_env("reacher")), make_reward_model(obs_act, "large"))),
    ("true reward, again", Monitor(make_env("reacher"))),
]:
    rates[name] = rate(env)
    print(f"{name:20s} {rates[name]:7.1f} steps/s")
baseline = (rates["true reward"] + rates["true reward, again"]) / 2
print(f"learned / true: {rates['learned reward'] / baseline:.3f} (target >= 0.95)")
