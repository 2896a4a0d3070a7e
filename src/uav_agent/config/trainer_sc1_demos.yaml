# SC1 from the packaged sc1 with demonstrations of the start recovery (docs/curriculum.md,
# SC1): what trainer_sc1_recovery.yaml does (the anchor let go of tilted states, failed
# starts retried), and a quarter of every batch drawn from the packaged sc1_recoveries
# (sac.demos: searched recoveries of the steep starts sc1 fails, made by
# scripts/recovery_demos.py), so the critic sees recoveries the actor does not fly yet.
# `make train RUN=sc1-d1 ARGS="-p config:=config/trainer_sc1_demos.yaml"`. Measured: worse
# than without them (checks 18-19/24 from 40 k steps on; last actor 71 % success).
# Layout: uav_agent.config (every key optional, unknown keys refused).
preset: fast
seed: 1
airframe: thesis
scenario: SC1
sac:                          # sc1's networks (init_from must match)
  target_entropy: -8.0
  critic_layer_norm: true
  actor_ema: 0.0005
  lr: 1.0e-4
  actor_delay_updates: 2000   # sc1's critics already value SC1's reward
  anchor_weight: 10.0         # the SC1 stage's weight ...
  anchor_release_tilt: 30.0   # ... let go of above 15 deg of tilt, none from 30 deg on
  demos: sc1_recoveries       # packaged demonstrations (uav_agent/data/demos)
  demo_ratio: 0.25            # 64 of each batch of 256
  augment_mirror: false
observation:
  stage: SC1
  velocity_frame: world
  position_clip: 2.5
pwm_map:
  mode: hover
  hover_max_pwm: 60
task:
  max_distance: 19.5
  terminate_outside_arena: true
  max_steps: 250
  distance_clip: 2.5
  terminal_penalty: 100.0
trainer:
  init_from: sc1
  retry_failed: 0.75          # a failed start is flown again with probability 0.75
  total_steps: 180000
  time_budget_s: 1800         # the SC1 stage's bound: 30 min on the 2-core machine
  log_every_s: 10
  eval_every_steps: 20000
  eval_starts: 24
  keep_best: true
  final_eval_starts: 100
  checkpoint_every_s: 30
  run_dir: runs
  observation_timeout_s: 5.0
