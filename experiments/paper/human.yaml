# The paper's human-rating setting (Section "Human-User Study"; Appendix
# "Dataset Overview"): R4 and RbRL learn from each participant's ratings of
# Reacher and Hopper clips, five reward models (seeds) per participant, then
# SAC trains on each learned reward; SAC on the true reward is the
# reference. The paper: 8 participants, 7 rated Reacher and 6 Hopper
# (tex:421-424); it averages per participant, then across participants,
# which `sweep report --per rater.participant` does:
#
#   sweep run experiments/paper/human.yaml
#   sweep report results/paper-human --per rater.participant --baseline r4
#
# The released dataset is not bundled: set `human_root` below (one place)
# to the folder holding Reacher_Human/ and Hopper_Human/ (an absolute path;
# a relative one is relative to each run directory). Each participant is a
# variant of r4 and of rbrl; `exclude` leaves out the tasks a participant
# did not rate: fill it from your copy of the dataset (a participant
# without pX_*.pkl files in a task's folder), e.g.
#   exclude:
#     - {env: hopper, method: [r4-p7, rbrl-p7, r4-p8, rbrl-p8]}
#     - {env: reacher, method: [r4-p8, rbrl-p8]}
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
  r4-p1: {use: r4, params: {rater: {participant: 1}}}
  r4-p2: {use: r4, params: {rater: {participant: 2}}}
  r4-p3: {use: r4, params: {rater: {participant: 3}}}
  r4-p4: {use: r4, params: {rater: {participant: 4}}}
  r4-p5: {use: r4, params: {rater: {participant: 5}}}
  r4-p6: {use: r4, params: {rater: {participant: 6}}}
  r4-p7: {use: r4, params: {rater: {participant: 7}}}
  r4-p8: {use: r4, params: {rater: {participant: 8}}}
  rbrl-p1: {use: rbrl, params: {rater: {participant: 1}}}
  rbrl-p2: {use: rbrl, params: {rater: {participant: 2}}}
  rbrl-p3: {use: rbrl, params: {rater: {participant: 3}}}
  rbrl-p4: {use: rbrl, params: {rater: {participant: 4}}}
  rbrl-p5: {use: rbrl, params: {rater: {participant: 5}}}
  rbrl-p6: {use: rbrl, params: {rater: {participant: 6}}}
  rbrl-p7: {use: rbrl, params: {rater: {participant: 7}}}
  rbrl-p8: {use: rbrl, params: {rater: {participant: 8}}}
  env_reward: {}
overrides:
  - when: {method: &raters [r4-p1, r4-p2, r4-p3, r4-p4, r4-p5, r4-p6, r4-p7, r4-p8, rbrl-p1, rbrl-p2, rbrl-p3, rbrl-p4, rbrl-p5, rbrl-p6, rbrl-p7, rbrl-p8]}
    params:
      rater: {source: human, human_root: ""}
      reward: {batch: 64, l2: 0, normalize: false}
  - when: {method: [r4-p1, r4-p2, r4-p3, r4-p4, r4-p5, r4-p6, r4-p7, r4-p8]}
    params: {strength: 1.0}
  - when: {env: reacher, method: *raters}
    params:
      reward: {updates: 15000, model: medium}
      sac: {total_episodes: 5000, total_steps: 250000, learning_starts: 100}
  - when: {env: hopper, method: *raters}
    params:
      reward: {updates: 3000, model: large}
      sac: {total_steps: 1000000, learning_starts: 100}
  - when: {env: reacher, method: env_reward}
    params: {sac: {total_episodes: 5000, total_steps: 250000, learning_starts: 100}}
  - when: {env: hopper, method: env_reward}
    params: {sac: {total_steps: 1000000, learning_starts: 100}}
resources:
  threads: 1
  time_limit: 8h
