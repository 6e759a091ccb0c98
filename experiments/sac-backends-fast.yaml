# Do the lean SAC backend's two fast settings learn what SB3's does?
# sac-backends.yaml again with bf16 (`sac.precision: bf16`) and with fp32
# multiplied through oneDNN (`sac.matmul: onednn`) on the lean side, each
# ≥ 2× SB3 per core on the Zen 5 EPYC at 256 × 256 (docs/benchmarks.md,
# SAC backends): SAC on the true reward, the same settings and seeds,
# Reacher and InvertedDoublePendulum, 30k steps; 16 seeds × 3 arms × 2
# tasks = 96 jobs, about 4–6 h on 2 cores of the Zen 5 EPYC (SB3's runs
# took 8–12 min each there, the bf16 ones 3–4; oneDNN's, at 2.04–2.26×
# SB3's speed, should take 4–6). Needs a CPU with bf16
# matrix instructions (AVX512-BF16 or AMX) for the bf16 arm: without them
# bf16 is emulated, under 5 steps/s. The test, its margin and its power
# were fixed before the run (docs/results.md, "sac-backends-fast"; first
# stated as sac-backends-bf16, with the bf16 arm only):
#
#   sweep run experiments/sac-backends-fast.yaml
#   sweep report results/sac-backends-fast --baseline env_reward --last 10 --equivalence 1
#
# SAC at SB3's defaults as in sac-backends.yaml; only `sac.backend`,
# `sac.precision` and `sac.matmul` differ.
name: sac-backends-fast
seeds: {count: 16}
envs: [reacher, inverted_double_pendulum]
params:
  sac:
    total_steps: 30000
    learning_starts: 100
methods:
  env_reward: {}
  env_reward-lean-bf16: {use: env_reward, params: {sac: {backend: lean, precision: bf16}}}
  env_reward-lean-onednn: {use: env_reward, params: {sac: {backend: lean, matmul: onednn}}}
stages:
  - name: train
resources:
  threads: 1
  memory: 4G
  time_limit: 2h
retry:
  retries: 1
