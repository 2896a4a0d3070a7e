# Smallest graph: a talker and a listener of uav_msgs/MotorCommand under /uav (standard ros2
# launch YAML: `ros2 launch uav_common demo.yaml`, here or on a ROS 2 install).
launch:
  - arg: {name: namespace, default: uav}
  - node: {pkg: uav_common, exec: demo_talker, name: talker, namespace: $(var namespace),
           on_exit: shutdown}
  - node: {pkg: uav_common, exec: demo_listener, name: listener, namespace: $(var namespace),
           on_exit: shutdown}
