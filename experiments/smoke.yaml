# The smallest real sweep: SB3 SAC on the true reward, two MuJoCo tasks, two
# seeds. Every job makes 300 gradient updates, so the learning path runs for
# real; the whole file takes about a minute on 2 cores once the Python
# environment exists. The test suite runs it.
name: smoke
description: Real workers with tiny budgets, for CI.
seeds: [0, 1]
envs: [reacher, inverted_double_pendulum]
methods: [env_reward]
params:
  total_steps: 600       # environment steps per job
  learning_starts: 300   # random steps first, then 300 SAC updates
  buffer_size: 10000
resources:
  threads: 1
  time_limit: 10m
retry:
  retries: 1
