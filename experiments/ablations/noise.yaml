# Label noise (paper, Appendix "Additional Results", Figure "noisy
# feedback"): on InvertedDoublePendulum, a fraction η of the rated
# trajectories is moved to the neighbouring class (±1 with probability ½
# each, inward at the ends), η = 0, 10, ..., 80%, for R4 and RbRL. The
# paper: R4 degrades gracefully, RbRL fails already at small η.
# Scale: as experiments/offline-mini.yaml (18 variants × 5 seeds, about
# 4 h on 2 cores); the paper's scale is experiments/paper/offline.yaml's
# IDP row.
name: ablation-noise
seeds: {count: 5}
envs: [inverted_double_pendulum]
methods:
  r4-noise0:   {use: r4,   params: {rater: {noise: 0.0}}}
  r4-noise10:   {use: r4,   params: {rater: {noise: 0.1}}}
  r4-noise20:   {use: r4,   params: {rater: {noise: 0.2}}}
  r4-noise30:   {use: r4,   params: {rater: {noise: 0.3}}}
  r4-noise40:   {use: r4,   params: {rater: {noise: 0.4}}}
  r4-noise50:   {use: r4,   params: {rater: {noise: 0.5}}}
  r4-noise60:   {use: r4,   params: {rater: {noise: 0.6}}}
  r4-noise70:   {use: r4,   params: {rater: {noise: 0.7}}}
  r4-noise80:   {use: r4,   params: {rater: {noise: 0.8}}}
  rbrl-noise0: {use: rbrl, params: {rater: {noise: 0.0}}}
  rbrl-noise10: {use: rbrl, params: {rater: {noise: 0.1}}}
  rbrl-noise20: {use: rbrl, params: {rater: {noise: 0.2}}}
  rbrl-noise30: {use: rbrl, params: {rater: {noise: 0.3}}}
  rbrl-noise40: {use: rbrl, params: {rater: {noise: 0.4}}}
  rbrl-noise50: {use: rbrl, params: {rater: {noise: 0.5}}}
  rbrl-noise60: {use: rbrl, params: {rater: {noise: 0.6}}}
  rbrl-noise70: {use: rbrl, params: {rater: {noise: 0.7}}}
  rbrl-noise80: {use: rbrl, params: {rater: {noise: 0.8}}}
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
