# PID baseline gains and limits (uav_agent.evaluation.pid.PidConfig; every field documented
# there). These are the defaults, tuned on the 216 SC0 corner starts of the thesis airframe.
pid:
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
