"""``ros2 run uav_agent policy``: fly an actor checkpoint (deterministic), lock-step or real-time.

Lock-step (default): resets episodes through ``sim/reset`` (episode i with ``seed + i``) and
answers every observation with a command stamped like it, publishing ``agent/episode`` per
episode; ``episodes:=N`` stops after N (:mod:`uav_agent.ros.episodes`, the loop the ``pid``
node and the graph evaluation fly too). Real-time (``mode:=realtime``): answers each new
odometry of any driver (the sim node in real time, or hardware) with the newest complete
observation, no resets, no ``/clock`` needed (:mod:`uav_agent.ros.realtime`). The actor, its
PWM map and its observation are one :class:`uav_agent.evaluation.protocol.ActorPolicy`; the
observation, reward and end of episode are those of the checkpoint's stored config, so the
policy sees what it was trained on.
"""
import sys

from rcl_interfaces.msg import FloatingPointRange
from rclpy.node import Node
import torch

from uav_agent.evaluation.protocol import ActorPolicy
from uav_agent.observation import needs_images, STAGES
from uav_agent.ros import episodes, realtime
from uav_agent.ros.contract import required_topics, run_agent_node
from uav_agent.ros.params import declare_flight_parameters, declarer
from uav_common import qos
from uav_common.realtime import realtime_topics


class PolicyNode(Node):
    """Loads the actor and its config; see module doc."""

    def __init__(self):
        """Declare parameters and load the checkpoint (a bad one fails naming the file)."""
        super().__init__('policy')
        p = declarer(self)
        self.ckpt = p('checkpoint', '', 'actor checkpoint: a packaged name (sc0) or a path')
        gain = p('integral_gain', -1.0, 'set-point integrator gain [1/s] (uav_agent.setpoint); '
                 "-1 = the checkpoint's policy.integral_gain, 0 = the raw actor",
                 floating_point_range=[FloatingPointRange(from_value=-1.0, to_value=100.0)])
        avoid = p('avoid_gain', -1.0, 'reactive obstacle avoidance gain [m] '
                  "(uav_agent.avoidance); -1 = the checkpoint's policy.avoid_gain, 0 = off",
                  floating_point_range=[FloatingPointRange(from_value=-1.0, to_value=10.0)])
        (self.mode, self.episodes, self.seed, self.timeout_s,
         self.realtime) = declare_flight_parameters(self, p)
        if not self.ckpt:
            raise ValueError('parameter checkpoint is empty: give -p checkpoint:=<actor.pt>')
        for name, value in (('integral_gain', gain), ('avoid_gain', avoid)):
            if -1.0 < value < 0.0:
                raise ValueError(f'parameter {name} = {value}: -1 (the checkpoint\'s) or >= 0')
        torch.set_num_threads(1)
        # the one deployable policy object: actor + its checkpoint's PWM map + observation
        self.policy = ActorPolicy(self.ckpt, integral_gain=None if gain < 0 else gain,
                                  avoid_gain=None if avoid < 0 else avoid)
        gain = self.policy.integrator.config.integral_gain
        avoid = self.policy.avoider.config.avoid_gain
        self.get_logger().info(f'policy {self.ckpt} ({self.policy.meta.get("env_steps", "?")} '
                               f'training steps), {self.policy.pwm_map.describe()}, set-point '
                               f'integrator {f"{gain:g}/s" if gain > 0 else "off"}, reactive '
                               f'avoidance {f"{avoid:g} m" if avoid > 0 else "off"}, mode '
                               f'{self.mode}')


def _spin(node: PolicyNode):
    config = node.policy.config
    stage = config.observation.stage
    if node.mode == qos.LOCKSTEP:
        return episodes.fly_lockstep(node, node.policy, required_topics(stage), config.task,
                                     node.episodes, node.seed, node.timeout_s)
    # the avoidance reads the rangers as measured, whatever the actor's stage reads
    required = realtime_topics(rangers='UAV_Ultrasonic_Sensors' in STAGES[stage] or
                               node.policy.avoider.enabled, codes=needs_images(stage))
    return realtime.run(node, node.policy, required, node.realtime)


def main(args=None):
    """Entry point of ``ros2 run uav_agent policy``."""
    return run_agent_node(PolicyNode, _spin, args)


if __name__ == '__main__':
    sys.exit(main())
