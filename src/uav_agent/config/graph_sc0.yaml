# The graph the SC0 trainer brings up (`ros2 run uav_agent trainer` unless attach:=true):
# the lock-step sim and the MCAP recorder. Standard ros2 launch YAML: it also runs with
# `ros2 launch uav_agent graph_sc0.yaml` on a ROS 2 install. The trainer writes a copy per run
# (runs/<run>/graph.yaml) with the recorder's output set to bags/<run> and the sim's seed,
# scenario and airframe set from the trainer config; record:=false drops the recorder. SC0
# needs no images, so no encoder and no cameras.
launch:
  - arg: {name: namespace, default: uav, description: vehicle namespace}
  - set_parameter: {name: use_sim_time, value: 'true'}
  - node:
      pkg: uav_sim
      exec: sim_node
      name: sim
      namespace: $(var namespace)
      on_exit: shutdown           # the graph ends with the sim
      sigterm_timeout: '10.0'
      param:
        - {name: mode, value: lockstep}
        - {name: rangers, value: false}
        - {name: cameras, value: false}
  - node:
      pkg: uav_bag
      exec: recorder
      name: recorder
      namespace: $(var namespace)
      sigterm_timeout: '10.0'     # no on_exit: a dead recorder (crash, full disk) does not stop
                                  # training; the trainer warns and its summary names the gap
      param:
        - from: $(find-pkg-share uav_bag)/config/recorder.yaml
