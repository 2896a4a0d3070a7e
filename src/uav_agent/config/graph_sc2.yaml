# The graph the SC2 trainer brings up (config/trainer_sc2.yaml): the lock-step sim with the
# rangers and both cameras (Table 5.1 enables the image codes in SC2), the encoder node in
# lock-step (codes stamped with the images' stamp; the trainer waits for them only when its
# stage reads them; online training off while the agent trains) and the MCAP recorder.
# Standard ros2 launch YAML. The trainer writes a copy per run (runs/<run>/graph.yaml) with the
# recorder's output set to bags/<run> and the sim's seed, scenario and airframe from the
# trainer config; record:=false drops the recorder.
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
        - {name: cameras, value: true}
  - node:
      pkg: uav_encoder
      exec: encoder_node
      name: encoder
      namespace: $(var namespace)
      on_exit: shutdown
      sigterm_timeout: '10.0'
      param:
        - from: $(find-pkg-share uav_encoder)/config/encoder.yaml
        - {name: mode, value: lockstep}
        - {name: online_training, value: false}
  - node:
      pkg: uav_bag
      exec: recorder
      name: recorder
      namespace: $(var namespace)
      sigterm_timeout: '10.0'     # no on_exit: a dead recorder (crash, full disk) does not stop
                                  # training; the trainer warns and its summary names the gap
      param:
        - from: $(find-pkg-share uav_bag)/config/recorder.yaml
