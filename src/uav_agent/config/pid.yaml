# `ros2 run uav_agent pid --ros-args --params-file config/pid.yaml` (a ROS parameter file;
# `evaluate --policy pid --pid-config config/pid.yaml` reads its gains too). Every key is a
# declared parameter of the pid node (a typo fails). gains.*: the cascade of
# uav_agent.evaluation.pid.PidConfig (every field documented there), tuned on the 216 SC0
# corner starts of the thesis airframe. vehicle.*: the airframe constants the cascade inverts;
# left out they are those of `airframe` (uav_sim's profile); set them for a real vehicle.
/**:
  ros__parameters:
    airframe: thesis          # thesis | ardrone2: defaults of vehicle.*
    mode: lockstep            # lockstep (sim/reset, episodes) | realtime (any driver)
    control_hz: 20.0          # [Hz] the sim's control rate / the driver's odometry rate
    episodes: 0               # lock-step episodes to fly then exit (0 = until Ctrl-C)
    seed: 0                   # lock-step: episode i resets with seed + i
    observation_timeout_s: 5.0
    stale_after_s: 0.25       # real time: a required topic older than this stops the commands
    target: [0.0, 0.0, 1.7]   # real time: target [m, world ENU] until a target message
    vehicle:
      mass: 0.10                                 # [kg]
      inertia: [5.217e-3, 6.959e-3, 1.126e-2]    # [kg m^2] Ixx, Iyy, Izz
      arm_length: 0.178                          # [m]
      thrust_coeffs: [1.5618e-4, 1.0395e-2, 0.13894]  # T = a2 pwm^2 + a1 pwm + a0 [N]
      yaw_torque_coeff: 0.001                    # [N m per pwm]
      yaw_signs: [-1, 1, -1, 1]                  # motors 1 FL, 2 FR, 3 RR, 4 RL
    gains:
      kp_pos_xy: 1.5
      kp_pos_z: 1.5
      pos_error_max_xy: 1.5
      pos_error_max_z: 0.6
      vel_max_xy: 1.5
      vel_max_z: 1.0
      kp_vel_xy: 2.5
      kp_vel_z: 3.0
      kd_vel_xy: 0.0
      ki_vel_xy: 0.3
      ki_vel_z: 1.5
      integral_max: 1.0
      tilt_max: 0.6
      acc_up_max: 3.0
      acc_down_max: 3.0
      k_att_rp: 5.0
      k_att_yaw: 0.6
      yaw_target: 0.0
      rate_max_rp: 3.5
      rate_max_yaw: 0.6
      k_rate_rp: 8.0
      k_rate_yaw: 3.0
      yaw_torque_max: 0.01
      thrust_boost_max: 3.0
      recovery_angle: 0.6
