# Does the lean SAC backend learn what SB3's does? SAC on the true reward
# with each backend, the same settings and the same seeds, on Reacher and
# InvertedDoublePendulum for 30k steps: 16 seeds × 2 backends × 2 tasks =
# 64 jobs, about 5 h on 2 cores of an AMD EPYC (SB3 ~49 and lean ~68 env
# steps/s per job; where a session is shorter, `--only
# seed=0,1,2,3,4,5,6,7` first, then the same command without `--only`
# resumes).
# The test, its margin and its power were fixed before the run
# (docs/results.md, "sac-backends"):
#
#   sweep run experiments/sac-backends.yaml
#   sweep report results/sac-backends --baseline env_reward --last 10 --equivalence 1
#
# SAC at SB3's defaults (256 × 256, batch 256, learning rate 3e-4, 1M
# buffer, 100 random warm-up steps: the paper's "SB3 defaults" and R4's
# code), targets every update; only `sac.backend` differs, so the two
# methods' job ids differ in that one parameter.
name: sac-backends
seeds: {count: 16}
envs: [reacher, inverted_double_pendulum]
params:
  sac:
    total_steps: 30000
    learning_starts: 100
methods:
  env_reward: {}
  env_reward-lean: {use: env_reward, params: {sac: {backend: lean}}}
stages:
  - name: train
resources:
  threads: 1
  memory: 4G
  time_limit: 2h
retry:
  retries: 1
