# The paper's human-rating setting (Section "Human-User Study"; Appendix
# "Dataset Overview"): R4 and RbRL learn from one participant's ratings of
# Reacher and Hopper clips, then SAC trains on the learned reward; SAC on
# the true reward is the reference. The released dataset is not bundled:
# point `human_root` at the folder holding Reacher_Human/ and Hopper_Human/
# (an absolute path; a relative one is relative to each run directory) for
# both methods, and pick the participant:
#
#   sweep run experiments/paper/human.yaml \
#     --set methods.r4.params.rater.human_root=/data/r4-human \
#     --set methods.rbrl.params.rater.human_root=/data/r4-human
#
# The paper's pilot used 100 rated trajectories per rater and 5 SAC seeds.
# Reward updates and model follow the offline table for Reacher; Hopper is
# not in that table: we use the Large model and 3000 updates (our choice).
# SAC as offline: SB3's defaults, 100 random warm-up steps; where the
# paper's text and the R4 code differ, the text (`protocol: paper`).
name: paper-human
seeds: {count: 5}
envs: [reacher, hopper]
params:
  # Where the paper's text and the code behind its printed numbers differ
  # (docs/methods.md, "Paper text vs reference code"), every such choice follows the
  # text; `--set params.protocol=reference` follows the code instead (IRLL/R4;
  # each baseline's own code). No choice is set on its own in this file.
  protocol: paper
methods:
  r4:
    params:
      rater: &human {source: human, human_root: "", participant: 1}
  rbrl:
    params:
      rater: *human
  env_reward: {}
overrides:
  - when: {method: [r4, rbrl]}
    params:
      reward: {batch: 64, l2: 0, normalize: false}
  - when: {method: r4}
    params: {strength: 1.0}
  - when: {env: reacher, method: [r4, rbrl]}
    params:
      reward: {updates: 15000, model: medium}
      sac: {total_episodes: 5000, total_steps: 250000, learning_starts: 100}
  - when: {env: hopper, method: [r4, rbrl]}
    params:
      reward: {updates: 3000, model: large}
      sac: {total_steps: 1000000, learning_starts: 100}
  - when: {env: reacher, method: env_reward}
    params: {total_episodes: 5000, total_steps: 250000, learning_starts: 100}
  - when: {env: hopper, method: env_reward}
    params: {total_steps: 1000000, learning_starts: 100}
resources:
  threads: 1
  time_limit: 8h
