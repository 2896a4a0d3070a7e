# SC0 with the `thesis` preset (Table 4.2 exactly, SAC v1, original PWM map): a reproduction
# of the original's settings, far slower per step (batch 4000, 256-256 critics).
preset: thesis
seed: 1
airframe: thesis
scenario: SC0
pwm_map: {mode: original}
observation: {stage: SC0}
trainer:
  total_steps: 150000
  time_budget_s: 0
  eval_every_steps: 25000
  final_eval_starts: 216
