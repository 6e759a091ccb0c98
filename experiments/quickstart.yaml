# Offline reward learning from ratings on Reacher: R4 vs RbRL vs SAC on the
# true reward, 3 seeds. One `collect` job trains SAC on the true reward and
# keeps every episode as the dataset; each `train` job rates it with the
# paper's Reacher bins, learns a reward model, then trains SAC on that
# reward and reports TAC (Kendall's tau-b of learned vs true returns).
# Scaled down from experiments/paper/offline.yaml to run in minutes.
name: quickstart
seeds: [0, 1, 2]
envs: [reacher]
methods: [r4, rbrl, env_reward]
stages:
  - name: collect
    over: [env]
    share: true    # reuse the dataset another file under results/ already collected
    seed: 0
    params:
      sac: {total_steps: 12000, learning_starts: 1000, buffer_size: 50000}
  - name: train
    needs: [collect]
overrides:
  # An ensemble of 3 Large models: a single model trained on 240 episodes
  # is exploited by SAC away from the data; the mean of three is exploited
  # far less (during development, with 3000 updates and 8000 SAC steps:
  # TAC over SAC's episodes 0.66-0.79 for the ensemble against 0.33-0.65
  # for one Large model, seeds 0-2). SAC sees r-hat scaled to unit spread
  # over the dataset (reward.normalize, the default); with the raw r-hat,
  # SAC's entropy bonus dominated and the true return did not improve.
  # This scale: 12-37 min for the jobs on 2 cores, R4 TAC 0.64-0.76 (the
  # same seeds give other runs on other kinds of CPU; docs/results.md).
  - when: {stage: train, method: [r4, rbrl]}
    params:
      rater: {bins: paper, trajectories: 200}
      reward: {model: large, members: 3, updates: 1000}
      sac: {total_steps: 7000, learning_starts: 500, buffer_size: 50000}
  - when: {stage: train, method: env_reward}
    params: {sac: {total_steps: 7000, learning_starts: 500, buffer_size: 50000}}
resources:
  threads: 1
  time_limit: 30m
retry:
  retries: 1
