# Number of rating classes (paper, Appendix "Additional Results", Figure
# "varying number of bins"): on Reacher, n equal-width classes over the
# dataset's range of returns, for R4 and RbRL. The paper does not list
# its n; we take 2, 3, 4, 6 and 8 (4 is the paper's default for Reacher).
# The paper: RbRL depends strongly on n, R4 stays consistent.
# Scale: as experiments/offline-mini.yaml (10 variants × 5 seeds, about
# 2.5 h on 2 cores).
name: ablation-classes
seeds: {count: 5}
envs: [reacher]
methods:
  r4-classes2:   {use: r4,   params: {rater: {n_classes: 2}}}
  r4-classes3:   {use: r4,   params: {rater: {n_classes: 3}}}
  r4-classes4:   {use: r4,   params: {rater: {n_classes: 4}}}
  r4-classes6:   {use: r4,   params: {rater: {n_classes: 6}}}
  r4-classes8:   {use: r4,   params: {rater: {n_classes: 8}}}
  rbrl-classes2: {use: rbrl, params: {rater: {n_classes: 2}}}
  rbrl-classes3: {use: rbrl, params: {rater: {n_classes: 3}}}
  rbrl-classes4: {use: rbrl, params: {rater: {n_classes: 4}}}
  rbrl-classes6: {use: rbrl, params: {rater: {n_classes: 6}}}
  rbrl-classes8: {use: rbrl, params: {rater: {n_classes: 8}}}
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
      rater: {bins: equal, span: data, trajectories: 1000}
      reward: {model: large, members: 3, updates: 2000}
      sac: {total_steps: 20000, learning_starts: 1000, buffer_size: 100000}
resources:
  threads: 1
  memory: 4G
  time_limit: 1h
retry:
  retries: 1
