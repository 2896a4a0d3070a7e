"""``ros2 run uav_agent pid``: the PID baseline as a lock-step policy node.

Flies episodes against the sim node exactly as ``ros2 run uav_agent policy`` flies an actor:
resets through ``sim/reset`` (the sim's own start sampler, seeded by episode), answers every
observation with a command stamped like it, and publishes ``agent/episode`` per episode.
``episodes:=N`` stops after N (0 = until Ctrl-C). ``mode:=realtime``: flies any driver in real
time, no resets (:mod:`uav_agent.ros.realtime`), toward ``target`` or the driver's ``target``.
"""
import dataclasses
import sys

import numpy as np
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from uav_agent.ros.params import declare_realtime_parameters
from uav_common import qos, topics
from uav_common.node_main import reject_unknown_parameters, run_node


#: airframe constants the PID node takes as parameters ``vehicle.<key>`` (uav_sim.airframe)
VEHICLE_PARAMETERS = {
    'mass': 'total mass [kg]',
    'inertia': 'principal moments of inertia Ixx, Iyy, Izz [kg m^2], base_link FLU',
    'arm_length': 'centre of mass to each rotor axis [m], rotors on the diagonals',
    'thrust_coeffs': 'a2, a1, a0 of the thrust per rotor T = a2 pwm^2 + a1 pwm + a0 [N]',
    'yaw_torque_coeff': 'reaction torque per rotor per PWM unit [N m]',
    'yaw_signs': 'sign of each rotor\'s reaction torque about +z, motors 1 FL, 2 FR, 3 RR, 4 RL',
}


def _param_value(value):
    """Return the ROS parameter value of an airframe field (tuples as lists of one type)."""
    if isinstance(value, (list, tuple)):
        kind = int if all(isinstance(v, int) for v in value) else float
        return [kind(v) for v in value]
    return float(value)


class PidNode(Node):
    """The PID baseline node; ``config/pid.yaml`` lists every parameter.

    Parameters: airframe, vehicle.*, gains.*, episodes, seed, observation_timeout_s,
    control_hz, mode, stale_after_s, target.
    """

    def __init__(self):
        """Declare parameters (read-only) and build the controller."""
        super().__init__('pid')
        from uav_msgs.msg import EpisodeReport
        from uav_sim.airframe import load_airframe, parse_airframe

        from uav_agent.evaluation.pid import PidConfig
        from uav_agent.evaluation.protocol import PidPolicy

        def p(name, default, description, **kw):
            return self.declare_parameter(name, default, ParameterDescriptor(
                description=description, read_only=True, **kw)).value
        self.airframe = p('airframe', 'thesis', 'airframe profile: the defaults of vehicle.*')
        base = load_airframe(self.airframe)
        # the airframe constants the gains act through, as parameters of their own (a driver
        # author sets those of the real vehicle; the defaults are the named profile's)
        vehicle = {key: p(f'vehicle.{key}', _param_value(getattr(base, key)), text)
                   for key, text in VEHICLE_PARAMETERS.items()}
        gains = {f.name: p(f'gains.{f.name}', float(getattr(PidConfig(), f.name)),
                           f'PidConfig.{f.name} (uav_agent.evaluation.pid)')
                 for f in dataclasses.fields(PidConfig)}
        self.episodes = p('episodes', 0, 'episodes before exiting (0 = until Ctrl-C)',
                          integer_range=[IntegerRange(from_value=0, to_value=1_000_000, step=1)])
        self.seed = p('seed', 0, 'seed of episode 0 (episode i resets with seed + i)',
                      integer_range=[IntegerRange(from_value=0, to_value=2 ** 31 - 1, step=1)])
        self.timeout_s = p('observation_timeout_s', 5.0, 'lock-step observation timeout [s]')
        self.control_hz = p('control_hz', 20.0, 'control rate [Hz] (the driver\'s odometry '
                            'rate in real time)')
        self.mode = p('mode', 'lockstep', 'lockstep | realtime')
        self.stale_after_s, self.target = declare_realtime_parameters(self, p)
        reject_unknown_parameters(self)
        if self.mode not in (qos.LOCKSTEP, qos.REALTIME):
            raise ValueError(f'parameter mode={self.mode!r}: expected lockstep or realtime')
        data = {k: getattr(base, k) for k in ('name', 'motor_time_constant',
                                              'hull_half_extents')}
        data.update({k: list(v) if isinstance(v, (list, tuple)) else v
                     for k, v in vehicle.items()})
        frame = parse_airframe(data, source=f'pid parameters vehicle.* (airframe {self.airframe})')
        self.policy = PidPolicy(frame, 1.0 / self.control_hz, PidConfig(**gains))
        self.report_pub = self.create_publisher(EpisodeReport, topics.AGENT_EPISODE,
                                                qos.report_qos())
        self.report = EpisodeReport()


def _fill_report(msg, traj, episode_id):
    from uav_agent.evaluation import metrics
    from uav_agent.task import EndReason
    m = metrics.episode_metrics(traj)
    reason = EndReason[traj.end_reason.upper()]
    msg.header.frame_id = topics.FRAME_WORLD
    msg.episode_id = int(episode_id)
    msg.steps = int(traj.steps)
    msg.episode_return = float(np.sum(traj.reward))
    msg.end_reason = int(reason)
    msg.terminated = reason in (EndReason.COLLISION, EndReason.TOO_FAR, EndReason.OUTSIDE_ARENA)
    msg.truncated = not msg.terminated
    msg.travelled_path = float(m['travelled_path'])
    msg.shortest_path = float(np.linalg.norm(traj.target - traj.position[0]))
    msg.final_error = float(m['final_error'])
    msg.mean_distance = float(m['mean_distance'])
    msg.scenario = traj.scenario
    return msg


def _fly(node: PidNode):
    from uav_agent.evaluation.graph_eval import fly_episode
    from uav_agent.evaluation.protocol import EpisodeSpec, TrajectoryRecorder
    from uav_agent.graph import GraphStepper
    from uav_agent.trainer_node import required_topics
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    stepper = GraphStepper(node, ex, required_topics('SC0'), timeout_s=node.timeout_s)
    if not stepper.wait_for_sim(60.0):
        node.get_logger().error(f'no {topics.SRV_RESET} service within 60 s')
        return 1
    if stepper.wait_for_recorder_if_present() is False:   # a recorded run: nothing lost
        node.get_logger().warn('the recorder did not subscribe to every step topic within '
                               '30 s: the bag may miss the first messages')
    recorder = TrajectoryRecorder()
    i = 0
    while node.context.ok() and (node.episodes == 0 or i < node.episodes):
        spec = EpisodeSpec(label=f'episode {i}', seed=node.seed + i, start=None)
        traj = fly_episode(stepper, node.policy, recorder, spec, 'SC0', i)
        node.report_pub.publish(_fill_report(node.report, traj, i + 1))
        node.get_logger().info(f'episode {i + 1}: {traj.steps} steps, return '
                               f'{node.report.episode_return:.1f}, {traj.end_reason}, mean '
                               f'distance {node.report.mean_distance:.3f} m')
        i += 1
    stepper.close()
    ex.remove_node(node)
    return 0


def _realtime(node: PidNode):
    from uav_agent.ros import realtime
    from uav_common.realtime import realtime_topics
    return realtime.run(node, node.policy, realtime_topics(), node.stale_after_s, node.target)


def main(args=None):
    """Entry point of ``ros2 run uav_agent pid``."""
    result = {}

    def spin(node):
        result['code'] = _fly(node) if node.mode == qos.LOCKSTEP else _realtime(node)
    code = run_node(PidNode, args=args, spin=spin)
    return result.get('code', code)


if __name__ == '__main__':
    sys.exit(main())
