"""A talker and a listener of ``uav_msgs/MotorCommand``: the smallest graph, for demos, tests."""
import sys

from uav_common import topics
from uav_common.node_main import run_node


def _make_talker():
    import numpy as np
    from rclpy.node import Node
    from uav_msgs.msg import MotorCommand

    from uav_common.qos import command_qos

    class Talker(Node):
        def __init__(self):
            super().__init__('demo_talker')
            self._pub = self.create_publisher(MotorCommand, topics.MOTOR_COMMAND, command_qos())
            self._msg = MotorCommand()
            self._pwm = np.zeros(4, dtype=np.float32)
            self._count = 0
            self.create_timer(0.1, self._tick)

        def _tick(self):
            self._count += 1
            self._pwm[:] = self._count % 100
            self._msg.header.stamp = self.get_clock().now().to_msg()
            self._msg.pwm = self._pwm
            self._pub.publish(self._msg)
            if self._count % 10 == 1:
                self.get_logger().info(f'published {self._count} commands')

    return Talker()


def _make_listener():
    from rclpy.node import Node
    from uav_msgs.msg import MotorCommand

    from uav_common.qos import command_qos

    class Listener(Node):
        def __init__(self):
            super().__init__('demo_listener')
            self._count = 0
            self.create_subscription(MotorCommand, topics.MOTOR_COMMAND, self._on_cmd,
                                     command_qos())

        def _on_cmd(self, msg):
            self._count += 1
            if self._count % 10 == 1:
                self.get_logger().info(f'received {self._count} commands, pwm[0]={msg.pwm[0]:.0f}')

    return Listener()


def talker_main(args=None):
    """Entry point of ``demo_talker``."""
    sys.exit(run_node(_make_talker, args))


def listener_main(args=None):
    """Entry point of ``demo_listener``."""
    sys.exit(run_node(_make_listener, args))
