# The paper's online setting (Section "Online Feedback Experiments";
# Appendix "Online Implementation Details", "Hyperparameters": the PEBBLE
# SAC table, "Online Hyperparameters" and the class edges per task): R4
# against PEBBLE, SURF, QPA and RbRL with simulated feedback, and SAC on
# the true reward, on six DeepMind Control tasks, 5 seeds: 180 runs.
# Faithful, for a GPU cluster: PEBBLE's SAC (2 × 1024, batch 1024) runs at
# about 3 steps/s on one CPU core, so a 1M-step run is days on CPU.
#
# Where the paper is silent we use the reference code and say so:
# - feedback budgets: the R4 code's (configs/online_envs.json): 100 rated
#   segments per run, 1000 on humanoid_stand; the baselines get the same
#   budget, so every method sees as much feedback. (QPA's own scripts give
#   quadruped 1000 and humanoid 10000 queries.) walker_stand has no R4
#   config; it takes walker_walk's values.
# - the dynamic schedule's waits: the R4 code's [10k, 10k, 20k, 30k, 30k,
#   30k, 40k, 40k, 40k, 50k] (humanoid: [10k]).
# - baselines (uniform schedule, their own defaults): B-Pref / SURF / QPA
#   scripts: a query every 20k steps (quadruped 30k, humanoid 5k) of 10
#   pairs (humanoid 50); PEBBLE 50 epochs, SURF 1000 and QPA 2000 (both
#   counted in samples); 9000 unsupervised steps after 1000 seed steps.
# - RbRL on PEBBLE's SAC (its code runs on PPO; see
#   python_workers/sweep_workers/methods/rbrl_online.py for each source):
#   9000 state-entropy steps after the 1000 seed steps and a critic reset,
#   as PEBBLE (its code pre-trains too); the first query uniform, then
#   disagreement; its code's reward ensemble, three 3 × 256 nets.
# - RbRL's classes: its code takes the number of classes as an argument;
#   we give it 5 equal-width classes on the episode-scaled segment return
#   [0, 1000], fixed (extended if a return passes 1000).
# - R4's L2: the paper's β (0.01, humanoid 0.005) on all tasks; the R4 code
#   uses 0 on quadruped.
# - paper vs code (`protocol: paper` below): R4's L2 on predicted returns
#   (the code's on parameters), B = 64 stacks (the code's 10), the top 30%
#   stratum (the code's bottom), the best window among all starts, a new
#   class for a return past the edges (the code drops it); B-Pref's skip
#   and equal thresholds ε × margin (its code ε² after the first query);
#   RbRL's empty leading class of zero width.
name: paper-online
seeds: {count: 5}
envs: [walker_walk, walker_stand, cheetah_run, quadruped_walk, quadruped_run, humanoid_stand]
methods: [r4_online, pebble, surf, qpa, rbrl_online, env_reward]
params:
  # Where the paper's text and the code behind its printed numbers differ
  # (docs/methods.md, "Paper text vs reference code"), every such choice follows the
  # text; `--set params.protocol=reference` follows the code instead (IRLL/R4;
  # each baseline's own code). No choice is set on its own in this file.
  protocol: paper
  # PEBBLE's SAC (Table "Hyperparameters of PEBBLE SAC"), for every method
  # (`sac:` is one path for all of them, so one layer reaches every job).
  # Actor and critic share one learning rate here, as in the paper.
  sac:
    total_steps: 1000000
    buffer_size: 1000000
    learning_starts: 1000
    net_arch: [1024, 1024]
    batch_size: 1024
    learning_rate: 1.0e-4
    init_temperature: 0.1
    alpha_learning_rate: 1.0e-4
    target_update_interval: 2
    tau: 0.005
    gamma: 0.99
stages:
  - name: train
overrides:
  # 2M steps on humanoid and quadruped (Table "Online Hyperparameters");
  # actor and critic lr 5e-4 on walker_walk and cheetah_run (Table
  # "Hyperparameters of PEBBLE SAC").
  - when: {env: [quadruped_walk, quadruped_run, humanoid_stand]}
    params: {sac: {total_steps: 2000000, buffer_size: 2000000}}
  - when: {env: [walker_walk, cheetah_run]}
    params: {sac: {learning_rate: 5.0e-4}}

  # Common to the reward learners: δ = 50, budget 100 (humanoid 1000).
  - when: {method: [r4_online, pebble, surf, qpa, rbrl_online]}
    params: {segment: 50, schedule: {budget: 100}}
  - when: {env: humanoid_stand, method: [r4_online, pebble, surf, qpa, rbrl_online]}
    params: {schedule: {budget: 1000}}

  # R4 (Table "Online Hyperparameters"): Large (1 × 100, tanh) × 3, lr 3e-4,
  # B = 64 (by the protocol), ε = 1, stratified sampling from the 50 newest episodes, the
  # dynamic schedule, 1000 reward updates, 10 ratings per session, β = 0.01.
  - when: {method: r4_online}
    params:
      pool: 50
      reward_net: {architecture: large, members: 3, tanh_output: true}
      train: {learning_rate: 3.0e-4, l2: 0.01}
      strength: 1.0
      max_updates: 1000
      selection: {how: stratified, top_fraction: 0.3, top_share: 0.3333333333333333, best_window: 0.5}
      schedule:
        kind: dynamic
        per_query: 10
        intervals: [10000, 10000, 20000, 30000, 30000, 30000, 40000, 40000, 40000, 50000]
  - when: {method: r4_online, env: humanoid_stand}
    params:
      max_updates: 500
      train: {l2: 0.005}
      schedule: {per_query: 20, intervals: [10000]}
  # The paper's class edges: fine for the first 40 ratings, then coarse.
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
  - when: {method: r4_online, env: [cheetah_run, quadruped_walk, quadruped_run]}
    params:
      teacher:
        start_edges: [0, 5, 10, 20, 30, 40, 50, 60, 80, 100, 150, 200, 300, 400, 500, 600, 800, 1000]
        end_edges: [0, 30, 60, 100, 200, 300, 400, 500, 600, 800, 1000]
  - when: {method: r4_online, env: humanoid_stand}
    params:
      teacher:
        start_edges: [0, 0.01, 10, 30, 50, 80, 100, 150, 200, 300, 400, 500, 600, 800, 1000]
        end_edges: []

  # Baselines: uniform schedule, their own reward models and query choices.
  - when: {method: [pebble, surf, qpa, rbrl_online]}
    params: {schedule: {kind: uniform, interval: 20000, per_query: 10}}
  - when: {method: [pebble, surf, qpa, rbrl_online], env: [quadruped_walk, quadruped_run]}
    params: {schedule: {interval: 30000}}
  - when: {method: [pebble, surf, qpa, rbrl_online], env: humanoid_stand}
    params: {schedule: {interval: 5000, per_query: 50}}
  - when: {method: [pebble, surf, qpa]}
    params:
      unsupervised_steps: 9000
      reset_critic: true
      reset_updates: 100
      teacher: {beta: -1.0, gamma: 1.0, eps_mistake: 0.0, eps_skip: 0.0, eps_equal: 0.0}
  - when: {method: pebble}
    params:
      pool: 100
      reward_net: {architecture: bpref, members: 3, tanh_output: true}
      selection: disagreement
      train: {epochs: 50, counting: passes, stop_accuracy: 0.97}
  - when: {method: surf}
    params:
      pool: 100
      reward_net: {architecture: bpref, members: 3, tanh_output: true}
      selection: disagreement
      train: {epochs: 1000, counting: samples, stop_accuracy: 2.0}
      threshold: 0.99
      unlabelled_weight: 1.0
      unlabelled_ratio: 4
      unlabelled_per_label: 100
      window: 5
      crop: 5
  - when: {method: qpa}
    params:
      pool: 100
      reward_net: {architecture: bpref, members: 1, tanh_output: true}
      selection: uniform
      recent_episodes: 10
      hybrid_fraction: 0.5
      hybrid_episodes: 10
      crop_min: 35
      crop_max: 45
      train: {epochs: 2000, counting: samples, stop_accuracy: 0.98}
  - when: {method: rbrl_online}
    params:
      unsupervised_steps: 9000
      reset_critic: true
      reset_updates: 100
      pool: 100
      reward_net: {architecture: bpref, members: 3, tanh_output: true}
      selection: {how: disagreement, first: uniform, candidates: 10}
      train: {epochs: 100, counting: passes, stop_accuracy: 0.97}
      k: 30
      teacher: {start_edges: [0, 200, 400, 600, 800, 1000], end_edges: []}
resources:
  threads: 1
  memory: 16G
  time_limit: 72h
retry:
  retries: 2
