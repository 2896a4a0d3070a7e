# `ros2 run uav_agent policy --ros-args --params-file config/policy.yaml -p checkpoint:=...`
policy:
  ros__parameters:
    checkpoint: ''            # actor checkpoint (runs/<run>/actor.pt)
    mode: lockstep            # lockstep: answer every observation; realtime: act on a timer
    episodes: 0               # lock-step episodes to fly then exit (0 = until Ctrl-C)
    rate_hz: 20.0             # real-time mode command rate [Hz]
    observation_timeout_s: 5.0
    use_sim_time: true
