# Soft-rank regularization strength ε (paper, Appendix "Additional
# Results", Figure "regularization strength"): R4 on
# InvertedDoublePendulum with ε from 0.065 to 1 (the paper: 83% of those
# runs learn a successful policy). The paper does not list its values; we
# take its lower end, 0.065, then 0.125, 0.25, 0.5 and the default 1.
# Scale: as experiments/offline-mini.yaml (5 variants × 5 seeds, about
# 1.2 h on 2 cores).
name: ablation-strength
seeds: {count: 5}
envs: [inverted_double_pendulum]
methods:
  r4-strength0065: {use: r4, params: {strength: 0.065}}
  r4-strength0125: {use: r4, params: {strength: 0.125}}
  r4-strength025: {use: r4, params: {strength: 0.25}}
  r4-strength05: {use: r4, params: {strength: 0.5}}
  r4-strength10: {use: r4, params: {strength: 1.0}}
stages:
  - name: collect        # the same jobs as offline-mini.yaml: run under one
    over: [env]          # results root, the datasets are collected once
    share: true
    seed: 0
    params: {sac: {total_steps: 30000, learning_starts: 1000, buffer_size: 100000}}
    # 30k SAC steps at SB3's 256 x 256: 52 min on a slow 2-core VM beside
    # a CI run, so the file's 1h would leave no margin.
    resources: {time_limit: 2h}
  - name: train
    needs: [collect]
overrides:
  - when: {stage: train}
    params:
      rater: {bins: paper, trajectories: 1000}
      reward: {model: large, members: 3, updates: 2000}
      sac: {total_steps: 20000, learning_starts: 1000, buffer_size: 100000}
resources:
  threads: 1
  memory: 4G
  time_limit: 1h
retry:
  retries: 1
