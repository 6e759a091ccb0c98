# The paper's ablation of R4's online design choices (Section "Ablations";
# Appendix Figure "querying_results"): R4 with and without stratified
# sampling and the dynamic feedback schedule — four variants. The paper
# names neither the three domains nor their settings; we use walker_stand
# and walker_walk at online-mini.yaml's CPU scale (the same SAC, budget and
# rater), so the full variant is online-mini's r4_online.
# Without stratified sampling, segments are uniform over the 50 newest
# episodes; without the dynamic schedule, queries come every 2,800 steps
# from step 2,000 (ten by step 27,200, as the dynamic waits give by 28,000).
name: online-sampling-schedule
seeds: {count: 3}
envs: [walker_stand, walker_walk]
methods:
  r4-stratified-dynamic: {use: r4_online}
  r4-stratified-uniform: {use: r4_online, params: {schedule: {kind: uniform}}}
  r4-random-dynamic:     {use: r4_online, params: {selection: {how: uniform}}}
  r4-random-uniform:     {use: r4_online, params: {selection: {how: uniform}, schedule: {kind: uniform}}}
params:
  sac:
    total_steps: 30000
    buffer_size: 30000
    learning_starts: 1000
    net_arch: [128, 128]
    batch_size: 128
    learning_rate: 5.0e-4
    init_temperature: 0.1
    alpha_learning_rate: 1.0e-4
    target_update_interval: 2
  segment: 50
  max_updates: 120
  normalize_reward: true
  schedule:
    budget: 100
    per_query: 10
    kind: dynamic
    intervals: [2000, 1000, 2000, 2000, 3000, 3000, 3000, 4000, 4000, 4000]
    first: 2000
    interval: 2800
stages:
  - name: train
overrides:
  - when: {env: walker_walk}
    params:
      teacher:
        start_edges: [0, 10, 20, 30, 40, 50, 60, 80, 100, 150, 200, 300, 400, 500, 600, 800, 1000]
        end_edges: [0, 30, 60, 100, 200, 300, 400, 500, 600, 800, 1000]
  - when: {env: walker_stand}
    params:
      teacher:
        start_edges: [0, 100, 130, 140, 150, 160, 170, 200, 300, 400, 500, 600, 800, 1000]
        end_edges: [0, 100, 140, 160, 200, 300, 400, 500, 600, 800, 1000]
resources:
  threads: 1
  memory: 4G
  time_limit: 1h
retry:
  retries: 1
