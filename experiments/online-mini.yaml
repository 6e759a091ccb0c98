# The paper's online comparison in miniature: R4 against PEBBLE, SURF, QPA
# and RbRL with simulated feedback, and SAC on the true reward, on
# walker_stand and walker_walk, 3 seeds: 36 runs sized for 2 CPU cores
# within 2 hours (docs/results.md has the measured time and the numbers). It
# aims to show the direction of the paper's result, not its numbers.
#
# What differs from experiments/paper/online.yaml, and why (CPU time):
# - SAC: 30k steps (paper 1M), 2 × 128 networks with batch 128 (PEBBLE's
#   2 × 1024, batch 1024, runs ~3 steps/s on one core); learning rate 5e-4
#   on both tasks (the paper: 1e-4 on walker_stand, tuned for 1M steps).
# - feedback: the same budget (100) and query size (10), asked within 30k
#   steps: R4's dynamic waits shrunk about tenfold, the baselines' uniform
#   interval 2,600 steps after 1,000 seed and 1,000 unsupervised steps.
# - pre-training: 1,000 state-entropy steps for PEBBLE, SURF, QPA and RbRL
#   (B-Pref: 9,000).
# - reward learning: R4 at most 120 steps per update (paper 1000); the
#   baselines' B-Pref networks 3 × 64 (B-Pref, RbRL: 3 × 256); SURF 60 sample-
#   epochs with μ = 2 and 10 unlabelled pairs per query item (SURF: 1000,
#   4, 100); QPA 300 sample-epochs of 20 crops per pair (QPA: 2000). These
#   keep reward learning near or below 15% of a run.
# - every learned reward is divided by its SD over the replay buffer after
#   each update (`normalize_reward`; the references use the raw r̂): in a
#   30k-step run, R4's rMSE reward (about one unit of segment return per
#   class) is otherwise small against SAC's entropy bonus.
name: online-mini
seeds: {count: 3}
envs: [walker_stand, walker_walk]
methods: [r4_online, pebble, surf, qpa, rbrl_online, env_reward]
params:
  sac:            # one SAC for every method
    total_steps: 30000
    buffer_size: 30000
    learning_starts: 1000
    net_arch: [128, 128]
    batch_size: 128
    learning_rate: 5.0e-4
    init_temperature: 0.1
    alpha_learning_rate: 1.0e-4
    target_update_interval: 2
stages:
  - name: train
overrides:
  - when: {method: [r4_online, pebble, surf, qpa, rbrl_online]}
    params:
      segment: 50
      schedule: {budget: 100, per_query: 10}
      normalize_reward: true
  - when: {method: r4_online}
    params:
      max_updates: 120
      schedule:
        kind: dynamic
        intervals: [2000, 1000, 2000, 2000, 3000, 3000, 3000, 4000, 4000, 4000]
  - when: {method: r4_online, env: walker_walk}
    params:
      teacher:
        start_edges: [0, 10, 20, 30, 40, 50, 60, 80, 100, 150, 200, 300, 400, 500, 600, 800, 1000]
        end_edges: [0, 30, 60, 100, 200, 300, 400, 500, 600, 800, 1000]
  - when: {method: r4_online, env: walker_stand}
    params:
      teacher:
        start_edges: [0, 100, 130, 140, 150, 160, 170, 200, 300, 400, 500, 600, 800, 1000]
        end_edges: [0, 100, 140, 160, 200, 300, 400, 500, 600, 800, 1000]
  - when: {method: [pebble, surf, qpa, rbrl_online]}
    params: {schedule: {kind: uniform, first: 2000, interval: 2600}}
  - when: {method: [pebble, surf, qpa, rbrl_online]}
    params:
      unsupervised_steps: 1000
      reward_net: {hidden: [64, 64, 64]}
  - when: {method: surf}
    params: {train: {epochs: 60}, unlabelled_ratio: 2, unlabelled_per_label: 10}
  # QPA counts each labelled pair as 20 crops (its data_aug_ratio): per
  # step the network runs once, the 20 crops' sums ~1.6x the work of one.
  # 300 sample-epochs: at most ~1,300 steps over the 10 updates (~36 s on
  # one loaded core, ~10% of a 30k-step run) if its 0.98 accuracy stop
  # never fires; with it, ~2-3% (measured; QPA: 2000).
  - when: {method: qpa}
    params: {train: {epochs: 300}}
  - when: {method: rbrl_online}
    params:
      teacher: {start_edges: [0, 200, 400, 600, 800, 1000], end_edges: []}
resources:
  threads: 1
  memory: 4G
  time_limit: 1h
retry:
  retries: 1
