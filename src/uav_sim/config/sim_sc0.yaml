# Parameters of uav_sim/sim_node for scenario SC0 (ros2 run uav_sim sim_node --ros-args
# --params-file config/sim_sc0.yaml). Every key is a declared parameter (a typo fails).
# SC0 (thesis 4.6.2 item 1): empty scene, target (0, 0, 1.7), the reference code's start grid. No cameras.
# The rangers publish `range` here; the SC0 stage does not observe them (22 base values), and the
# SC0 training graph (config/graph_sc0.yaml) turns them off.
/**:
  ros__parameters:
    scenario: SC0
    airframe: thesis          # thesis | ardrone2
    mode: lockstep            # lockstep (training, evaluation) | realtime
    physics_hz: 240
    control_hz: 20            # one command per 0.05 s (the reference code)
    camera_hz: 20
    rangers: true
    ray_count: 16             # rays per ranger cone (thesis: 500 random rays)
    ranger_fov: 0.5236        # [rad] full cone angle
    cameras: false
    image_size: 64
    camera_fov_deg: 60.0
    sampler: discretized_uniform
    imu_noise_std: 0.0
    motor_lag: false
    command_delay_s: 0.0      # [s] actuation delay: the previous command acts this long
    seed: -1                  # -1 = fresh entropy; the agent reseeds through sim/reset
    real_time_factor: 1.0     # realtime mode only
    command_timeout: 0.5      # [s sim] realtime mode: stale command cut to zero PWM
    lockstep_warn_after: 2.0  # [s wall] lockstep mode: warn when no command arrives
