# The graph the SC2 trainer brings up (config/trainer_sc2.yaml): the lock-step sim with the
# rangers and both cameras (Table 5.1 enables the image codes in SC2), the encoder node in
# lock-step (codes stamped with the images' stamp; the trainer waits for them only when its
# stage reads them; online training off while the agent trains) and the MCAP recorder. The
# trainer writes a copy per run (runs/<run>/graph.yaml) with the recorder's output set to
# bags/<run> and the sim's seed, scenario and airframe from the trainer config; record:=false
# drops the recorder.
namespace: uav
shutdown_timeout: 10.0
parameters:
  use_sim_time: true
nodes:
  - name: sim
    package: uav_sim
    executable: sim_node
    parameters:
      - {mode: lockstep, rangers: true, cameras: true}
  - name: encoder
    package: uav_encoder
    executable: encoder_node
    parameters:
      - encoder.yaml
      - {mode: lockstep, online_training: false}
  - name: recorder
    package: uav_common
    executable: recorder
    parameters: [recorder.yaml]
    required: false             # a dead recorder (crash, full disk) does not stop training:
                                # the trainer warns and its summary names the missing stretch
