# SC0 (empty scenario) training with the `fast` preset: `ros2 run uav_agent trainer`.
# Layout: uav_agent.config (every key optional, unknown keys refused). Seeds: `seed` seeds the
# sim's start-state sampler (first reset), the network initialisation, exploration and replay.
preset: fast
seed: 1
airframe: thesis
scenario: SC0
sac:                          # overrides of the `fast` preset (uav_agent/sac.py)
  target_entropy: -8.0        # -|A| = -4 leaves the noisy policy hovering elsewhere than its
                              # mean (the deterministic policy evaluated): 0.42-0.43 m vs
                              # 0.52-0.54 m on the corners after 120k steps (in-process runs)
  lr_end: 1.0e-4              # learning rate 1e-3 -> 1e-4 linearly over the run: the policy's
  lr_decay_steps: 148000      # hover point wanders less from one evaluation to the next
  critic_layer_norm: true     # LayerNorm in the critics: steadier late checks (seed 1: worst
                              # 0.30 m against 0.82 m without; docs/learner_sweep.md)
  actor_ema: 0.0005           # the deployed actor is a Polyak average of the online one
                              # (~2,000 updates; seed 3: worst late check 0.31 against 0.59 m)
  augment_mirror: true        # each sampled transition -> one of its 4 mirror images
                              # (uav_agent/symmetry.py): the biggest single gain measured
observation:
  stage: SC0                  # Table 5.1: 22 values enabled
  velocity_frame: world
pwm_map:
  mode: hover                 # a = 0 hovers; 'original' = clip(100 a, 0, 100) of the thesis
  hover_max_pwm: 60           # PWM at a = +1 (thrust-to-weight ~4.7: room to right a 45 deg
                              # tilt); 0 = 4.5 x hover (40.5 for the thesis airframe)
task:
  max_distance: 19.5
  # SC0 has no global limit (Table 5.1 enables UAV_Global_Limit from SC1 on; the original code
  # ended SC0 episodes only by distance): leaving the flight limit does not end an SC0 episode.
  terminate_outside_arena: false
  max_steps: 250
policy:                       # how the deterministic policy is flown (checks, final test,
  integral_gain: 0.5          # deployment; never in training): a set-point integrator [1/s]
                              # cancels the actor's learnt hover offset (uav_agent/setpoint.py;
                              # packaged sc0: steady-state error 0.051 -> 0.001 m, fresh starts)
trainer:
  tilted_starts: 0.2          # 1 in 5 training episodes starts with roll, pitch, yaw each at
                              # +-45 deg (0.6 % of the grid's draws): every seed's last actor
                              # then survives all 216 corners (README, learning result)
  total_steps: 150000        # ~18-19 min through the graph on the 2-core machine
                              # (LayerNorm critics cost ~25 % of the update rate)
  time_budget_s: 1200         # 20 min cap (the step budget ends the run first)
  log_every_s: 10
  eval_every_steps: 5000      # selection check (~3 s each): keeps actor_best.pt
  eval_starts: 24
  eval_set: tilted            # held out: corner attitudes at non-corner grid positions
  keep_best: true
  final_eval_starts: 216      # the test: all corner starts, best and last actor
  checkpoint_every_s: 30      # a kill -9 loses at most 30 s (a save: <= 0.3 s, ~1 %)
  run_dir: runs
  observation_timeout_s: 5.0
