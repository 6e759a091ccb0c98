# Does the lean SAC backend learn what SB3's does under an online method?
# PEBBLE (whose SAC hooks every preference baseline uses: relabelling,
# state-entropy pre-training, critic reset) with each backend, exactly as
# online-mini runs it on walker_walk (that file's header says why each
# setting differs from the paper); only `sac.backend` (and for the third
# arm `sac.precision`) differs. 16 seeds × 3 arms = 48 jobs, about 1.5 h
# on 2 cores of the AVX2 EPYC, 45 min on the Zen 5 EPYC (estimated from
# the speeds measured there). The test, its margin and its power were
# fixed before the run (docs/results.md, "sac-backends-online"; the bf16
# arm added, before any run, on 2026-12-24):
#
#   sweep run experiments/sac-backends-online.yaml
#   sweep report results/sac-backends-online --baseline pebble --last 10 --equivalence 1
name: sac-backends-online
seeds: {count: 16}
envs: [walker_walk]
params:
  sac:            # online-mini's SAC
    total_steps: 30000
    buffer_size: 30000
    learning_starts: 1000
    net_arch: [128, 128]
    batch_size: 128
    learning_rate: 5.0e-4
    init_temperature: 0.1
    alpha_learning_rate: 1.0e-4
    target_update_interval: 2
  # online-mini's PEBBLE
  segment: 50
  schedule: {budget: 100, per_query: 10, kind: uniform, first: 2000, interval: 2600}
  normalize_reward: true
  unsupervised_steps: 1000
  reward_net: {hidden: [64, 64, 64]}
methods:
  pebble: {}
  pebble-lean: {use: pebble, params: {sac: {backend: lean}}}
  pebble-lean-bf16: {use: pebble, params: {sac: {backend: lean, precision: bf16}}}
stages:
  - name: train
resources:
  threads: 1
  memory: 4G
  time_limit: 1h
retry:
  retries: 1
