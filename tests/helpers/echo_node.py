"""A separate process for round-trip tests.

For every uav_msgs message type it subscribes ``rt/in/<Type>`` twice: typed (re-published typed on
``rt/out/<Type>``) and raw (serialized bytes re-published as bytes on ``rt/raw_out/<Type>``). It
serves ``rt/reset`` (ResetEpisode) echoing the request into the response.
"""
import sys

from rclpy.node import Node

from uav_common.node_main import run_node
from uav_common.qos import command_qos

TYPES = ('MotorCommand', 'RangeArray', 'ImageCodes', 'VehicleStatus', 'EpisodeReport')


class Echo(Node):
    def __init__(self):
        super().__init__('echo')
        import uav_msgs.msg as m
        from uav_msgs.srv import ResetEpisode
        self._keep = []
        for name in TYPES:
            cls = getattr(m, name)
            pub = self.create_publisher(cls, f'rt/out/{name}', command_qos())
            raw_pub = self.create_publisher(cls, f'rt/raw_out/{name}', command_qos())
            self._keep.append(self.create_subscription(
                cls, f'rt/in/{name}', lambda msg, p=pub: p.publish(msg), command_qos()))
            self._keep.append(self.create_subscription(
                cls, f'rt/in/{name}', lambda data, p=raw_pub: p.publish(data), command_qos(),
                raw=True))
        self.create_service(ResetEpisode, 'rt/reset', self._on_reset)
        self.get_logger().info('echo ready')

    def _on_reset(self, req, resp):
        resp.success = True
        resp.message = f'seed={req.seed} scenario={req.scenario}'
        resp.episode_id = 41
        resp.start_pose = req.start_pose
        resp.target = req.target
        resp.stamp.sec = 77
        return resp


if __name__ == '__main__':
    sys.exit(run_node(Echo))
