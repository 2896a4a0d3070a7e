# `ros2 run uav_agent policy --ros-args --params-file config/policy.yaml -p checkpoint:=sc0`
# (a ROS parameter file; every key is a declared parameter of the policy node, a typo fails).
/**:
  ros__parameters:
    checkpoint: ''            # a packaged name (sc0, sc1, sc2, sc2t, sc3, sc3t) or a checkpoint
    integral_gain: -1.0       # set-point integrator [1/s]: -1 = the checkpoint's, 0 = raw actor
    avoid_gain: -1.0          # reactive obstacle avoidance [m]: -1 = the checkpoint's, 0 = off
    mode: lockstep            # lockstep: sim/reset + every observation; realtime: any driver
    episodes: 0               # lock-step episodes to fly then exit (0 = until Ctrl-C)
    observation_timeout_s: 5.0
    stale_after_s: 0.25       # real time: a required topic older than this stops the commands
    target: [0.0, 0.0, 1.7]   # real time: target [m, world ENU] until a target message
    use_sim_time: true        # lock-step with the sim's /clock; false on hardware
