# The smallest real sweep, run by the test suite: every stage and method
# with tiny budgets on two MuJoCo tasks and two seeds. Every job makes 300
# SAC gradient updates, so the learning paths run for real; the whole file
# takes a couple of minutes on 2 cores once the Python environment exists.
name: smoke
description: Real workers with tiny budgets, for CI.
seeds: [0, 1]
envs: [reacher, inverted_double_pendulum]
methods: [env_reward, r4, rbrl]
params:
  sac:                   # every job's SAC, collect's and train's
    total_steps: 600     # environment steps per job
    learning_starts: 300 # random steps first, then 300 SAC updates
    buffer_size: 10000
stages:
  - name: collect          # the offline dataset: SAC on the true reward
    over: [env]
    share: true            # reuse a dataset another store already collected
  - name: train
    needs: [collect]
overrides:
  - when: {stage: train, method: [r4, rbrl]}
    params:
      # Tiny datasets miss the paper's bins: rate on the data's own range.
      rater: {bins: equal, span: data, n_classes: 3, trajectories: 30}
      reward: {model: medium, updates: 100}
resources:
  threads: 1
  time_limit: 10m
retry:
  retries: 1
