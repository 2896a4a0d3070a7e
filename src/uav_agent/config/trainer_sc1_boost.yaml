# SC1 from the packaged sc1 with the PWM map boosted to the full range (docs/curriculum.md,
# SC1): trainer_sc1_recovery.yaml (the anchor let go of tilted states, failed starts
# retried), and above a = 0.9 the map rises to PWM 100 (pwm_map.boost_from / boost_pwm;
# below the knee sc1's own map, so sc1 acts as before): the search recovers 29 of 42 draws
# sc1 fails with the full range, 24 within PWM 60 (scripts/recovery_demos.py).
# `make train RUN=sc1-b1 ARGS="-p config:=config/trainer_sc1_boost.yaml"`.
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
  augment_mirror: false
observation:
  stage: SC1
  velocity_frame: world
  position_clip: 2.5
pwm_map:
  mode: hover
  hover_max_pwm: 60
  boost_from: 0.9             # above a = 0.9 (PWM 54.9) ...
  boost_pwm: 100.0            # ... the map rises to the full range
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
