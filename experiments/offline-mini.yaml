# The paper's offline comparison in miniature: R4 vs RbRL vs SAC on the
# true reward, on Reacher and InvertedDoublePendulum, 5 seeds, sized to
# finish within 2 hours on 2 cores (about 1.9 h from the measured job
# times in docs/results.md, which also has the results). It
# aims to show the direction of the paper's result, not its numbers:
# SAC runs are 20k steps against the paper's 250k-650k.
#
# What differs from experiments/paper/offline.yaml, and why:
# - collect: 30k SAC steps per env, enough to span the paper's bins.
# - rated trajectories: 1000 (as the paper), oversampled from a smaller
#   dataset where a class is short.
# - reward model: an ensemble of 3 Large models, 2000 updates (the paper:
#   one Medium model, 15000 / 3000 updates); a short SAC run exploits a
#   single small model away from the data (see quickstart.yaml).
# - reward.normalize (default): SAC sees r̂ scaled to unit spread over the
#   dataset (see RewardParams.normalize in python_workers/sweep_workers/offline.py).
# The ablation files in experiments/ablations/ use the same collect jobs,
# so they reuse these datasets when run under the same results root.
name: offline-mini
seeds: {count: 5}
envs: [reacher, inverted_double_pendulum]
methods: [r4, rbrl, env_reward]
stages:
  - name: collect
    over: [env]
    share: true
    seed: 0
    params: {sac: {total_steps: 30000, learning_starts: 1000, buffer_size: 100000}}
    # 30k SAC steps at SB3's 256 x 256: 52 min on a slow 2-core VM beside
    # a CI run, so the file's 1h would leave no margin.
    resources: {time_limit: 2h}
  - name: train
    needs: [collect]
overrides:
  - when: {stage: train, method: [r4, rbrl]}
    params:
      rater: {bins: paper, trajectories: 1000}
      reward: {model: large, members: 3, updates: 2000}
      sac: {total_steps: 20000, learning_starts: 1000, buffer_size: 100000}
  - when: {stage: train, method: env_reward}
    params: {sac: {total_steps: 20000, learning_starts: 1000, buffer_size: 100000}}
resources:
  threads: 1
  memory: 4G
  time_limit: 1h
retry:
  retries: 1
