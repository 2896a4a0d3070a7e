"""``ros2 run uav_agent policy``: fly an actor checkpoint (deterministic), lock-step or real-time.

Lock-step (default): resets episodes through ``sim/reset`` and answers every observation with a
command stamped like it, publishing ``agent/episode`` per episode; ``episodes:=N`` stops after
N. Real-time: on a timer at ``rate_hz`` it acts on the latest complete observation (no resets:
the sim runs on its own clock). The observation, reward and end of episode are those of the
checkpoint's stored config, so the policy sees what it was trained on.
"""
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
import torch

from uav_agent import checkpoint
from uav_agent.action import PwmMap
from uav_agent.errors import ObservationTimeout
from uav_agent.observation import ObservationBuilder
from uav_agent.task import Task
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
        self.ckpt = p('checkpoint', '', 'actor checkpoint (runs/<run>/actor.pt)')
        self.mode = p('mode', 'lockstep', 'lockstep | realtime')
        self.episodes = p('episodes', 0, 'lock-step episodes before exiting (0 = until Ctrl-C)',
                          integer_range=[IntegerRange(from_value=0, to_value=1_000_000, step=1)])
        self.rate_hz = p('rate_hz', 20.0, 'real-time command rate [Hz]',
                         floating_point_range=[FloatingPointRange(from_value=0.1,
                                                                  to_value=1000.0)])
        self.timeout_s = p('observation_timeout_s', 5.0, 'lock-step observation timeout [s]',
                           floating_point_range=[FloatingPointRange(from_value=0.01,
                                                                    to_value=600.0)])
        reject_unknown_parameters(self)
        if self.mode not in (qos.LOCKSTEP, qos.REALTIME):
            raise ValueError(f'parameter mode={self.mode!r}: expected lockstep or realtime')
        if not self.ckpt:
            raise ValueError('parameter checkpoint is empty: give -p checkpoint:=<actor.pt>')
        torch.set_num_threads(1)
        self.actor, self.config, pwm_params, meta = checkpoint.load_actor(self.ckpt)
        self.pwm_map = PwmMap.from_params(self.config.pwm_map, pwm_params)
        self.task = Task(self.config.task, ObservationBuilder(self.config.observation,
                                                              self.pwm_map))
        self._obs_t = torch.zeros(1, 54)
        from uav_msgs.msg import EpisodeReport
        self.report_pub = self.create_publisher(EpisodeReport, topics.AGENT_EPISODE,
                                                qos.report_qos())
        self._report = EpisodeReport()
        self.get_logger().info(f'policy {self.ckpt} ({meta.get("env_steps", "?")} training '
                               f'steps), {self.pwm_map.describe()}, mode {self.mode}')

    def act(self, obs):
        """Deterministic action (4,) float32 of ``obs`` (54,)."""
        with torch.inference_mode():
            self._obs_t[0] = torch.from_numpy(obs)
            return self.actor(self._obs_t)[0].numpy()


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
    pwm = np.zeros(4, dtype=np.float32)
    done = 0
    while node.context.ok() and (node.episodes == 0 or done < node.episodes):
        try:
            obs = node.task.reset(stepper.reset())
            while True:
                stepper.send(node.pwm_map.to_pwm(node.act(obs), out=pwm))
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
    from uav_common import lockstep
    from uav_msgs.msg import MotorCommand
    from uav_agent.trainer_node import required_topics
    col = lockstep.StepCollector(node, required_topics(node.config.observation.stage),
                                 qos.sensor_qos(qos.REALTIME))
    pub = node.create_publisher(MotorCommand, topics.MOTOR_COMMAND, qos.command_qos())
    cmd = MotorCommand()
    cmd.header.frame_id = topics.FRAME_BASE
    state = {'episode': None, 'last': np.zeros(4, np.float32)}
    pwm = np.zeros(4, dtype=np.float32)

    def tick():
        s = col.pop_complete(lambda stamp: True, latest=True)
        if s is None:
            return
        s.last_command = state['last'].copy()
        if s.episode_id != state['episode']:
            state['episode'] = s.episode_id
            obs = node.task.reset(s)
        else:
            obs, *_ = node.task.step(s)
        node.pwm_map.to_pwm(node.act(obs), out=pwm)
        cmd.header.stamp.sec, cmd.header.stamp.nanosec = divmod(s.stamp_ns, 1_000_000_000)
        cmd.pwm[:] = pwm
        state['last'][:] = pwm
        pub.publish(cmd)
    node.create_timer(1.0 / node.rate_hz, tick)
    import rclpy
    rclpy.spin(node)
    return 0


def main(args=None):
    """Entry point of ``ros2 run uav_agent policy``."""
    result = {}
    from uav_agent.trainer_node import default_namespace_args

    def spin(node):
        result['code'] = _lockstep(node) if node.mode == qos.LOCKSTEP else _realtime(node)
    code = run_node(PolicyNode, args=default_namespace_args(args), spin=spin)
    return result.get('code', code)
