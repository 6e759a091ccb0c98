# The online methods' smallest real run, for the test suite: every online
# method and `env_reward` on walker_stand, one seed, 2,600 steps (under
# three 1000-step episodes). Warm-up, pre-training and query intervals are
# shrunk so each reward-learning run makes three queries, three reward
# updates and three relabellings; the code path is the full one.
name: online-smoke
description: Real online workers with tiny budgets, for CI.
seeds: [0]
envs: [walker_stand]
methods: [env_reward, pebble, surf, qpa, rbrl_online, r4_online]
params:
  sac:            # one SAC for every method
    total_steps: 2600
    learning_starts: 200
    batch_size: 64
    buffer_size: 5000
    net_arch: [64, 64]
    init_temperature: 0.1
    alpha_learning_rate: 1.0e-4
    target_update_interval: 2
stages:
  - name: train
overrides:
  - when: {method: [pebble, surf, qpa, rbrl_online, r4_online]}
    params:
      segment: 20
      # Queries at steps 1000, 1700 and 2400, 6 items each, budget 18.
      schedule: {first: 1000, interval: 700, intervals: [1000, 700], per_query: 6, budget: 18}
  - when: {method: [pebble, surf, qpa, rbrl_online]}
    params: {unsupervised_steps: 500, reset_updates: 10, train: {epochs: 5}}
  - when: {method: surf}
    params: {unlabelled_per_label: 5}
  - when: {method: r4_online}
    params: {max_updates: 30, normalize_reward: true}
resources:
  threads: 1
  time_limit: 10m
retry:
  retries: 0
