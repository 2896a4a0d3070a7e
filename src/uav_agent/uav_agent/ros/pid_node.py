"""``ros2 run uav_agent pid``: the PID baseline as a policy node, lock-step or real-time.

Flies exactly as ``ros2 run uav_agent policy`` flies an actor, through the same loops: lock-step
episodes through ``sim/reset`` (episode i with ``seed + i``), ``agent/episode`` per episode,
``episodes:=N`` stops after N (0 = until Ctrl-C) (:mod:`uav_agent.ros.episodes`); or
``mode:=realtime``: any driver in real time, no resets (:mod:`uav_agent.ros.realtime`), toward
``target`` or the driver's ``target``. Gains (``gains.*``) and the airframe constants the cascade
inverts (``vehicle.*``) are parameters; ``config/pid.yaml`` lists them all.
"""
import dataclasses
import sys

from rclpy.node import Node

from uav_agent.evaluation.pid import PidConfig
from uav_agent.evaluation.protocol import PidPolicy
from uav_agent.ros import episodes, realtime
from uav_agent.ros.contract import required_topics, run_agent_node
from uav_agent.ros.params import declare_flight_parameters, declarer
from uav_agent.task import TaskConfig
from uav_common import qos
from uav_common.realtime import realtime_topics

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

    Parameters: airframe, vehicle.*, gains.*, control_hz, mode, episodes, seed,
    observation_timeout_s, stale_after_s, target.
    """

    def __init__(self):
        """Declare parameters (read-only) and build the controller."""
        super().__init__('pid')
        from uav_sim.airframe import load_airframe, parse_airframe
        p = declarer(self)
        self.airframe = p('airframe', 'thesis', 'airframe profile: the defaults of vehicle.*')
        base = load_airframe(self.airframe)
        # the airframe constants the gains act through, as parameters of their own (a driver
        # author sets those of the real vehicle; the defaults are the named profile's)
        vehicle = {key: p(f'vehicle.{key}', _param_value(getattr(base, key)), text)
                   for key, text in VEHICLE_PARAMETERS.items()}
        gains = {f.name: p(f'gains.{f.name}', float(getattr(PidConfig(), f.name)),
                           f'PidConfig.{f.name} (uav_agent.evaluation.pid)')
                 for f in dataclasses.fields(PidConfig)}
        self.control_hz = p('control_hz', 20.0, 'control rate [Hz] (the driver\'s odometry '
                            'rate in real time)')
        (self.mode, self.episodes, self.seed, self.timeout_s,
         self.realtime) = declare_flight_parameters(self, p)
        data = {k: getattr(base, k) for k in ('name', 'motor_time_constant',
                                              'hull_half_extents')}
        data.update({k: list(v) if isinstance(v, (list, tuple)) else v
                     for k, v in vehicle.items()})
        frame = parse_airframe(data, source=f'pid parameters vehicle.* (airframe {self.airframe})')
        self.policy = PidPolicy(frame, 1.0 / self.control_hz, PidConfig(**gains))


def _spin(node: PidNode):
    if node.mode == qos.LOCKSTEP:
        return episodes.fly_lockstep(node, node.policy, required_topics('SC0'), TaskConfig(),
                                     node.episodes, node.seed, node.timeout_s)
    return realtime.run(node, node.policy, realtime_topics(), node.realtime)


def main(args=None):
    """Entry point of ``ros2 run uav_agent pid``."""
    return run_agent_node(PidNode, _spin, args)


if __name__ == '__main__':
    sys.exit(main())
