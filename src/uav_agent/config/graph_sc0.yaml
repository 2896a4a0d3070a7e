# The graph the SC0 trainer brings up (`ros2 run uav_agent trainer` unless attach:=true):
# the lock-step sim and the MCAP recorder. The trainer writes a copy per run (runs/<run>/
# graph.yaml) with the recorder's output set to bags/<run> and the sim's seed, scenario and
# airframe set from the trainer config; record:=false drops the recorder. SC0 needs no images,
# so no encoder and no cameras.
namespace: uav
shutdown_timeout: 10.0
parameters:
  use_sim_time: true
nodes:
  - name: sim
    package: uav_sim
    executable: sim_node
    parameters:
      - {mode: lockstep, rangers: false, cameras: false}
  - name: recorder
    package: uav_common
    executable: recorder
    parameters: [recorder.yaml]
    required: false             # a dead recorder (crash, full disk) does not stop training:
                                # the trainer warns and its summary names the missing stretch
