# SC1 from the packaged sc1 with a reward for straight flight (docs/curriculum.md, SC1):
# trainer_sc1.yaml (the stage sc1 was trained with) plus task.k_cross_track, minus the speed
# across the straight line to the target (uav_agent/task.py): beyond distance_clip (2.5 m)
# the distance term is flat, and sc1 flies arcs (path efficiency 80.7 % from level starts).
# `make train RUN=sc1-x1 ARGS="-p config:=config/trainer_sc1_straight.yaml"`.
# Layout: uav_agent.config (every key optional, unknown keys refused).
preset: fast
seed: 1
airframe: thesis
scenario: SC1
sac:                          # as the SC1 stage (the networks must match init_from's)
  target_entropy: -8.0
  critic_layer_norm: true
  actor_ema: 0.0005
  lr: 1.0e-4
  actor_delay_updates: 10000  # critics alone first: they valued the reward without the term
  anchor_weight: 10.0         # + w ||a - a_sc1||^2 in the actor loss (the SC1 stage's weight)
  augment_mirror: false       # the arena, its bases and UAV_Position_Env are not symmetric
observation:
  stage: SC1                  # Table 5.1: + rangers, global limit, absolute position
  velocity_frame: world
  position_clip: 2.5          # [m] starts up to ~12 m away read like 2.5 m ones (SC0's corners
                              # are <= 2.2 m away, so the SC0 actor's behaviour there is kept)
pwm_map:
  mode: hover
  hover_max_pwm: 60
task:
  max_distance: 19.5
  terminate_outside_arena: true   # Table 5.1: UAV_Global_Limit from SC1 on
  max_steps: 250
  distance_clip: 2.5          # departures from eq. 4.3 (uav_agent/task.py)
  terminal_penalty: 100.0     # without the next term the worst step is 1.5 - 2.5 = -1 and ending
                              # the episode costs 100 >= 1 / (1 - 0.99); the term is unbounded
                              # (-3 at 3 m/s across), so that bound no longer covers every flight
  k_cross_track: 1.0          # [s/m] minus 1 per m/s across the line to the target
trainer:
  init_from: sc1              # packaged SC1 actor + critics (same stage: nothing switched)
  total_steps: 180000
  time_budget_s: 1800         # the stage's bound: 30 min on the 2-core machine
  log_every_s: 10
  eval_every_steps: 10000     # selection check: 24 seeded world draws (eval_seed 1000...)
  eval_starts: 24
  keep_best: true
  final_eval_starts: 100      # the test: world draws seeded 7..106 (= evaluate --episodes 100)
  checkpoint_every_s: 30      # a kill -9 loses at most 30 s (a save: <= 0.3 s, ~1 %)
  run_dir: runs
  observation_timeout_s: 5.0
