# The graph the SC3 trainer brings up (config/trainer_sc3.yaml): the lock-step sim with the ten
# rangers (Table 5.1 enables UAV_Ultrasonic_Sensors from SC1 on) and the MCAP recorder. The
# trainer writes a copy per run (runs/<run>/graph.yaml) with the recorder's output set to
# bags/<run> and the sim's seed, scenario and airframe from the trainer config; record:=false
# drops the recorder. SC3 reads no images (Table 5.1): no cameras, no encoder; the people
# walk in the sim.
namespace: uav
shutdown_timeout: 10.0
parameters:
  use_sim_time: true
nodes:
  - name: sim
    package: uav_sim
    executable: sim_node
    parameters:
      - {mode: lockstep, rangers: true, cameras: false}
  - name: recorder
    package: uav_common
    executable: recorder
    parameters: [recorder.yaml]
    required: false             # a dead recorder (crash, full disk) does not stop training:
                                # the trainer warns and its summary names the missing stretch
