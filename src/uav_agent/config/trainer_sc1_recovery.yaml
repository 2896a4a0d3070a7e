# SC1 from the packaged sc1, to learn the start recovery (docs/curriculum.md, SC1): the
# anchor lets go of tilted states (sac.anchor_release_tilt: full weight up to 15 deg, none
# from 30 deg on), so the critic alone shapes the recovery from SC1's tilted starts while the
# near-level flight stays held, and a failed start is flown again with probability 0.75
# (trainer.retry_failed). `make train RUN=sc1-r1 ARGS="-p
# config:=config/trainer_sc1_recovery.yaml"`. Measured: it did not learn the recovery.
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
