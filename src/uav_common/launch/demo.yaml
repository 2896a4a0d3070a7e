# Smallest graph: a talker and a listener of uav_msgs/MotorCommand under /uav.
namespace: uav
shutdown_timeout: 5.0
nodes:
  - name: talker
    package: uav_common
    executable: demo_talker
  - name: listener
    package: uav_common
    executable: demo_listener
