# The graph the SC3 trainer brings up (config/trainer_sc3.yaml): the lock-step sim with the ten
# rangers (Table 5.1 enables UAV_Ultrasonic_Sensors from SC1 on) and the MCAP recorder.
# Standard ros2 launch YAML. The trainer writes a copy per run (runs/<run>/graph.yaml) with the
# recorder's output set to bags/<run> and the sim's seed, scenario and airframe from the
# trainer config; record:=false drops the recorder. SC3 reads no images (Table 5.1): no
# cameras, no encoder; the people walk in the sim.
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
        - {name: rangers, value: true}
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
