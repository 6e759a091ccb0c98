# The paper's offline setting (Section "Offline Feedback Experiments";
# Appendix "Hyperparameters", Tables "Offline Hyperparameters", "Model
# Architecture", "Common Hyperparameters"): R4 vs RbRL vs the environment
# reward on Reacher, InvertedDoublePendulum and HalfCheetah, 5 seeds.
# Faithful, for a cluster: HalfCheetah's SAC runs are 1M steps (~3.5 h on
# one CPU core each); the whole grid is ~100 CPU-hours.
#
# Where the paper is silent we say so and use the reference code (IRLL/R4):
# - collect length: not given; we train the data-collecting SAC for 100k
#   steps (Reacher, IDP) and 1M (HalfCheetah), enough to span every bin.
# - rated trajectories: 1000 (the reference README's --num_trajectories).
# - SAC episodes on the learned reward: the reference's configs/envs.json
#   (5000, 650, 1000); total_steps only caps them.
# - paper vs code (`protocol: paper` below): discounted predicted returns,
#   class edges b[k] <= G < b[k+1], noise by reassignment, and SAC's initial
#   temperature 0.1 (the paper's SB3 table; its text says "default SB3
#   parameters", whose auto temperature starts at 1.0, as the R4 code's
#   SAC does); offline uses no L2 term, as the reference (reward.l2: 0).
# - SAC sees the raw learned reward, as in the reference (reward.normalize:
#   false); our shorter files scale it to unit spread (see offline.py).
# - SAC's random warm-up: 100 steps (learning_starts), SB3's default, which
#   the paper says it uses ("default SB3 SAC parameters", r4-paper.tex:1436)
#   and the R4 code's SAC test trains from (`num_timesteps >= 100`); the
#   collect job's SAC uses the same.
name: paper-offline
seeds: {count: 5}
envs: [reacher, inverted_double_pendulum, half_cheetah]
methods: [r4, rbrl, env_reward]
params:
  # Where the paper's text and the code behind its printed numbers differ
  # (docs/methods.md, "Paper text vs reference code"), every such choice follows the
  # text; `--set params.protocol=reference` follows the code instead (IRLL/R4;
  # each baseline's own code). No choice is set on its own in this file.
  protocol: paper
stages:
  - name: collect
    over: [env]
    share: true    # reuse the dataset another file under results/ already collected
    seed: 0
  - name: train
    needs: [collect]
overrides:
  # The dataset: SB3 SAC (default hyperparameters) on the true reward.
  - when: {stage: collect, env: [reacher, inverted_double_pendulum]}
    params: {sac: {total_steps: 100000, learning_starts: 100}}
  - when: {stage: collect, env: half_cheetah}
    params: {sac: {total_steps: 1000000, learning_starts: 100}}

  # Reward learning, common: B = 64, paper bins, 1000 rated trajectories.
  - when: {stage: train, method: [r4, rbrl]}
    params:
      rater: {bins: paper, trajectories: 1000}
      reward: {batch: 64, learning_rate: 3.0e-4, gamma: 0.99, l2: 0, normalize: false}
  - when: {stage: train, method: r4}
    params: {strength: 1.0}
  - when: {stage: train, method: rbrl}
    params: {k: 30}

  # Per environment: reward updates, model, bins (Table "Offline
  # Hyperparameters") and SAC episodes.
  - when: {stage: train, env: reacher, method: [r4, rbrl]}
    params:
      reward: {updates: 15000, model: medium}
      sac: {total_episodes: 5000, total_steps: 250000, learning_starts: 100}
  - when: {stage: train, env: inverted_double_pendulum, method: [r4, rbrl]}
    params:
      reward: {updates: 3000, model: medium}
      sac: {total_episodes: 650, total_steps: 650000, learning_starts: 100}
  - when: {stage: train, env: half_cheetah, method: [r4, rbrl]}
    params:
      reward: {updates: 1000, model: large}
      sac: {total_episodes: 1000, total_steps: 1000000, learning_starts: 100}
  - when: {stage: train, env: reacher, method: env_reward}
    params: {sac: {total_episodes: 5000, total_steps: 250000, learning_starts: 100}}
  - when: {stage: train, env: inverted_double_pendulum, method: env_reward}
    params: {sac: {total_episodes: 650, total_steps: 650000, learning_starts: 100}}
  - when: {stage: train, env: half_cheetah, method: env_reward}
    params: {sac: {total_episodes: 1000, total_steps: 1000000, learning_starts: 100}}
resources:
  threads: 1
  memory: 8G
  time_limit: 8h
retry:
  retries: 2
  backoff: 30s
