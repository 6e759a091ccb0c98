# Does the lean SAC backend in bf16 learn what SB3's does? sac-backends.yaml
# again with `sac.precision: bf16` on the lean side: SAC on the true reward,
# the same settings and seeds, Reacher and InvertedDoublePendulum, 30k
# steps; 16 seeds × 2 backends × 2 tasks = 64 jobs, about 1.7 h on 2 cores
# of the Zen 5 EPYC (SB3 ~110 and lean bf16 ~280 env steps/s per job,
# measured quiet there). Needs a CPU with bf16 matrix instructions
# (AVX512-BF16 or AMX): without them bf16 is emulated, under 5 steps/s.
# The test, its margin and its power were fixed before the run
# (docs/results.md, "sac-backends-bf16"):
#
#   sweep run experiments/sac-backends-bf16.yaml
#   sweep report results/sac-backends-bf16 --baseline env_reward --last 10 --equivalence 1
#
# SAC at SB3's defaults as in sac-backends.yaml; only `sac.backend` and
# `sac.precision` differ.
name: sac-backends-bf16
seeds: {count: 16}
envs: [reacher, inverted_double_pendulum]
params:
  sac:
    total_steps: 30000
    learning_starts: 100
methods:
  env_reward: {}
  env_reward-lean-bf16: {use: env_reward, params: {sac: {backend: lean, precision: bf16}}}
stages:
  - name: train
resources:
  threads: 1
  memory: 4G
  time_limit: 2h
retry:
  retries: 1
