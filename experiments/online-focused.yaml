# One focused test of the paper's online claim on a 2-core budget of about
# 2 hours: R4 against the strongest baseline of online-mini on the task
# where they differed most, with 5 seeds and 100k SAC steps (3.3× online-
# mini's), stated before it ran (docs/results.md, "online-focused").
#
# - Task: walker_walk, where online-mini (before the baseline fixes) put
#   R4 furthest from the preference methods (final return 46 ± 7 against
#   PEBBLE's 170 ± 23).
# - Baseline: the baseline with the highest mean final return on
#   walker_walk in online-mini measured with the current code: SURF, at
#   13420cf (141.5 against PEBBLE's 136.7, QPA's 125.0 and RbRL's 107.6;
#   docs/results.md). The file named `pebble` until that measurement was
#   in; this line changed before the run, and does not change after it.
# - Test: Welch's t on final return (last 10 episodes) and AUC, two-sided,
#   α = 0.05, one comparison per metric (no correction across the two: the
#   final return is the primary outcome). With n = 5 per method its
#   minimum detectable effect at 80% power is 2.02 SD (noncentral t,
#   df = 8); at 1 SD the power is 0.29.
# - Everything else is online-mini's (its header says why each differs
#   from the paper): the same feedback budget (100 in queries of 10) and
#   schedules, so all feedback arrives in the first ~30k steps and the
#   remaining 70k steps show what each learned reward is worth; the replay
#   buffer holds the whole run (100k).
name: online-focused
seeds: {count: 5}
envs: [walker_walk]
methods: [r4_online, surf]
stages:
  - name: train
overrides:
  - when: {method: [r4_online, surf]}
    params:
      sac:
        total_steps: 100000
        buffer_size: 100000
        learning_starts: 1000
        net_arch: [128, 128]
        batch_size: 128
        learning_rate: 5.0e-4
        init_temperature: 0.1
        alpha_learning_rate: 1.0e-4
        target_update_interval: 2
      segment: 50
      schedule: {budget: 100, per_query: 10}
      normalize_reward: true
  - when: {method: r4_online}
    params:
      max_updates: 120
      schedule:
        kind: dynamic
        intervals: [2000, 1000, 2000, 2000, 3000, 3000, 3000, 4000, 4000, 4000]
      teacher:
        start_edges: [0, 10, 20, 30, 40, 50, 60, 80, 100, 150, 200, 300, 400, 500, 600, 800, 1000]
        end_edges: [0, 30, 60, 100, 200, 300, 400, 500, 600, 800, 1000]
  # SURF as online-mini runs it (its header says why each setting).
  - when: {method: surf}
    params:
      schedule: {kind: uniform, first: 2000, interval: 2600}
      unsupervised_steps: 1000
      reward_net: {hidden: [64, 64, 64]}
      train: {epochs: 60}
      unlabelled_ratio: 2
      unlabelled_per_label: 10
resources:
  threads: 1
  memory: 4G
  time_limit: 3h
retry:
  retries: 1
