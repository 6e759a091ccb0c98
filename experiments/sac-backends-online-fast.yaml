# Do the lean SAC backend's fast settings at walker_walk's 128 × 128 learn
# what SB3's does under PEBBLE? There the lean backend in fp32 (torch's
# own matmuls; `sac.matmul: onednn` is slower at this width) and in bf16
# (`sac.precision: bf16`) both run at about 2× SB3 per core or more on the
# Zen 5 EPYC (docs/benchmarks.md, SAC backends). sac-backends-online asked
# it with 16 seeds and could not tell (neither arm equivalent nor
# different; its 90% intervals ~60 wide against a margin of ±40). This is
# the comparison again with 32 fresh seeds (16–47, none of them run
# before), exactly as sac-backends-online runs PEBBLE: 32 seeds × 3 arms =
# 96 jobs, about 2.5 h on 2 cores of the Zen 5 EPYC (from
# sac-backends-online's 48 runs in 65.7 min there; longer when the host is
# busy). Needs a CPU with bf16 matrix instructions (AVX512-BF16 or AMX)
# for the bf16 arm: without them bf16 is emulated, under 5 steps/s. The
# test, its margin and its power were fixed before the run
# (docs/results.md, "sac-backends-online-fast"; first stated as
# sac-backends-online-bf16, with the bf16 arm only):
#
#   sweep run experiments/sac-backends-online-fast.yaml
#   sweep report results/sac-backends-online-fast --baseline pebble --last 10 --equivalence 1
name: sac-backends-online-fast
seeds: {start: 16, count: 32}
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
