# SC2 with the avoidance as teacher (an option, measured in docs/curriculum.md, "SC2 and SC3"):
# `ros2 run uav_agent trainer --ros-args -p config:=config/trainer_sc2_teacher.yaml` starts
# from the packaged SC2 actor and its critics (trainer.init_from: sc2) on SC2's graph
# (config/graph_sc2.yaml) and anchors the actor to sc2 flown with the reactive avoidance
# (sac.anchor_avoid_gain: a_0(shift(s)), uav_agent.avoidance.ObservationShift), so the actor
# learns to avoid on its own, on the states it flies. Layout: uav_agent.config.
preset: fast
seed: 1
airframe: thesis
scenario: SC2
sac:                          # sc2's networks (init_from must match)
  target_entropy: -8.0
  critic_layer_norm: true
  actor_ema: 0.0005
  lr: 1.0e-4
  actor_delay_updates: 10000  # the critics fit the fresh replay first
  anchor_weight: 100.0        # the teacher dominates the actor loss (SC3's weight)
  anchor_avoid_gain: 0.5      # [m] the avoidance's gain, chosen on the check draws (docs/curriculum.md)
  augment_mirror: false
observation:
  stage: SC2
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
  init_from: sc2
  previous_check: 0.25        # SC2 again: the measured run had it (it costs check time only)
  total_steps: 300000
  time_budget_s: 2100         # 35 min on the 2-core machine
  log_every_s: 10
  eval_every_steps: 10000
  eval_starts: 24
  keep_best: true
  final_eval_starts: 100
  checkpoint_every_s: 30
  run_dir: runs
  observation_timeout_s: 5.0
