"""``ros2 run uav_agent policy``: fly an actor checkpoint (deterministic), lock-step or real-time.

Lock-step (default): resets episodes through ``sim/reset`` and answers every observation with a
command stamped like it, publishing ``agent/episode`` per episode; ``episodes:=N`` stops after
N. Real-time (``mode:=realtime``): answers each new odometry of any driver (the sim node in
real time, or hardware) with the newest complete observation, no resets, no ``/clock`` needed
(:mod:`uav_agent.ros.realtime`). The observation, reward and end of episode are those of the
checkpoint's stored config, so the policy sees what it was trained on.
"""
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
import torch

from uav_agent.errors import ObservationTimeout
from uav_agent.evaluation.protocol import ActorPolicy
from uav_agent.ros.params import declare_realtime_parameters
from uav_common import qos, topics
from uav_common.node_main import reject_unknown_parameters, run_node


class PolicyNode(Node):
    """Loads the actor and its config; see module doc."""

    def __init__(self):
        """Declare parameters and load the checkpoint (a bad one fails naming the file)."""
        super().__init__('policy')

        def p(name, default, description, **kw):
            return self.declare_parameter(name, default, ParameterDescriptor(
                description=description, read_only=True, **kw)).value
        self.ckpt = p('checkpoint', '', 'actor checkpoint: a packaged name (sc0) or a path')
        self.mode = p('mode', 'lockstep', 'lockstep | realtime')
        self.episodes = p('episodes', 0, 'lock-step episodes before exiting (0 = until Ctrl-C)',
                          integer_range=[IntegerRange(from_value=0, to_value=1_000_000, step=1)])
        self.timeout_s = p('observation_timeout_s', 5.0, 'lock-step observation timeout [s]',
                           floating_point_range=[FloatingPointRange(from_value=0.01,
                                                                    to_value=600.0)])
        self.stale_after_s, self.target = declare_realtime_parameters(self, p)
        reject_unknown_parameters(self)
        if self.mode not in (qos.LOCKSTEP, qos.REALTIME):
            raise ValueError(f'parameter mode={self.mode!r}: expected lockstep or realtime')
        if not self.ckpt:
            raise ValueError('parameter checkpoint is empty: give -p checkpoint:=<actor.pt>')
        torch.set_num_threads(1)
        # the one deployable policy object: actor + its checkpoint's PWM map + observation
        self.policy = ActorPolicy(self.ckpt)
        self.config = self.policy.config
        self.task = self.policy.task
        from uav_msgs.msg import EpisodeReport
        self.report_pub = self.create_publisher(EpisodeReport, topics.AGENT_EPISODE,
                                                qos.report_qos())
        self._report = EpisodeReport()
        self.get_logger().info(f'policy {self.ckpt} ({self.policy.meta.get("env_steps", "?")} '
                               f'training steps), {self.policy.pwm_map.describe()}, mode '
                               f'{self.mode}')


def _lockstep(node: PolicyNode):
    from uav_agent.graph import GraphStepper
    from uav_agent.rosconv import fill_episode_report
    from uav_agent.trainer_node import required_topics
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    stepper = GraphStepper(node, ex, required_topics(node.config.observation.stage),
                           timeout_s=node.timeout_s)
    if not stepper.wait_for_sim(60.0):
        node.get_logger().error(f'no {topics.SRV_RESET} service within 60 s')
        return 1
    if stepper.wait_for_recorder_if_present() is False:   # a recorded run: nothing lost
        node.get_logger().warn('the recorder did not subscribe to every step topic within '
                               '30 s: the bag may miss the first messages')
    done = 0
    while node.context.ok() and (node.episodes == 0 or done < node.episodes):
        try:
            obs = node.task.reset(stepper.reset())
            while True:
                stepper.send(node.policy.pwm_of(obs))
                obs, _, term, trunc, _ = node.task.step(stepper.receive())
                if term or trunc:
                    break
        except ObservationTimeout as exc:
            if not node.context.ok():
                break
            node.get_logger().warn(f'{exc}; resetting')
            node.task.cut()
        s = node.task.stats
        node.report_pub.publish(fill_episode_report(node._report, s))
        done += 1
        node.get_logger().info(f'episode {s.episode_id}: {s.steps} steps, return '
                               f'{s.episode_return:.1f}, {s.end_reason.name}, mean distance '
                               f'{s.mean_distance:.3f} m')
    ex.remove_node(node)
    return 0


def _realtime(node: PolicyNode):
    from uav_agent.observation import needs_images, STAGES
    from uav_agent.ros import realtime
    from uav_common.realtime import realtime_topics
    stage = node.config.observation.stage
    required = realtime_topics(rangers='UAV_Ultrasonic_Sensors' in STAGES[stage],
                               codes=needs_images(stage))
    return realtime.run(node, node.policy, required, node.stale_after_s, node.target)


def main(args=None):
    """Entry point of ``ros2 run uav_agent policy``."""
    result = {}
    from uav_agent.trainer_node import default_namespace_args

    def spin(node):
        result['code'] = _lockstep(node) if node.mode == qos.LOCKSTEP else _realtime(node)
    code = run_node(PolicyNode, args=default_namespace_args(args), spin=spin)
    return result.get('code', code)
