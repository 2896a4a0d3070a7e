# Curriculum stage SC1 (free arena): `ros2 run uav_agent trainer --ros-args -p
# config:=config/trainer_sc1.yaml` starts from the packaged SC0 actor and its critics
# (trainer.init_from: sc0) and brings up config/graph_sc1.yaml (sim with rangers, recorder).
# Layout: uav_agent.config (every key optional, unknown keys refused).
preset: fast
seed: 1
airframe: thesis
scenario: SC1
sac:                          # as the SC0 stage (the networks must match init_from's) ...
  target_entropy: -8.0
  critic_layer_norm: true
  actor_ema: 0.0005
  lr: 1.0e-4                  # ... but a fine-tuning learning rate
  actor_delay_updates: 10000  # critics alone first: they valued SC0's reward
  anchor_weight: 10.0         # + w ||a - a_sc0||^2 in the actor loss. Without both the policy
                              # fell from 23/24 to 4/24 successes in 8,000 updates; with the
                              # delay alone to 0/24 after 4,000 actor updates; with the
                              # anchor it held 23/24 (docs/curriculum.md)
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
  distance_clip: 2.5          # departures from eq. 4.3 (uav_agent/task.py): the worst step is
  terminal_penalty: 100.0     # 1.5 - 2.5 = -1, and ending the episode costs 100 >= 1 / (1 - 0.99),
                              # so crashing never pays more than flying on
trainer:
  init_from: sc0              # packaged SC0 actor + critics (function-preserving switch)
  previous_check: 0.25        # the previous stage's check at the switch and through the first
                              # 25 % (previous_checks.csv; curve --previous): no collapse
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
