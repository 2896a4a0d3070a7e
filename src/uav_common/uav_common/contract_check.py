"""``ros2 run uav_common contract_check``: check a live driver (or the sim) against the contract.

Run it beside the driver, in its namespace: ``ros2 run uav_common contract_check --ros-args -r
__ns:=/uav [-p mode:=lockstep]``. It records what the driver publishes for ``duration_s``
(answering each odometry with ``hover_pwm`` on all four motors, so run a real vehicle with its
propellers off), then sends one NaN command and, in real time, stops commanding to see the
driver's command timeout. Prints one row per check (topics and types, QoS, rates, stamps,
frames, values, NaN command, command timeout) and exits 0 when none fails, 1 otherwise (2 on
bad parameters). The judgement is :mod:`uav_common.contract` (pure Python).
"""
import sys
import time

import numpy as np
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from uav_common import contract, qos, topics
from uav_common.convert import fill_command, stamp_to_ns
from uav_common.node_main import described, reject_unknown_parameters, run_node

_OBSERVE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                      reliability=ReliabilityPolicy.BEST_EFFORT)


def _policy_name(value):
    return getattr(value, 'name', str(value)).upper()


class ContractCheck(Node):
    """Records the driver's topics and answers (module doc)."""

    def __init__(self):
        """Declare the parameters; subscribe to every driver topic (best-effort: sees all)."""
        super().__init__('contract_check')

        def p(name, default, description, between=None):
            return self.declare_parameter(name, default,
                                          described(description, default, between)).value
        self.mode = p('mode', 'realtime', 'realtime | lockstep (the mode the agent will use)')
        self.duration_s = p('duration_s', 3.0, 'observation window [s]', (0.5, 600.0))
        self.min_rate_hz = p('min_rate_hz', 5.0, 'lowest acceptable odometry rate [Hz]',
                             (0.1, 1000.0))
        self.hover_pwm = p('hover_pwm', 9.0, 'PWM [%] sent on all motors while observing '
                           '(9.0 hovers the thesis airframe; 0 = send nothing, skip the '
                           'timeout check)', (0.0, 100.0))
        self.timeout_s = p('command_timeout_s', 1.0, 'real time: the driver must cut the '
                           'motors within this many seconds without a command', (0.05, 60.0))
        self.discovery_s = p('discovery_s', 10.0, 'wait this long for the driver\'s odometry',
                             (0.1, 600.0))
        reject_unknown_parameters(self)
        if self.mode not in qos.MODES:
            raise ValueError(f'parameter mode={self.mode!r}: expected one of {qos.MODES}')
        from uav_msgs.msg import MotorCommand
        self.records = {t: contract.TopicRecord() for t in contract.REQUIRED + contract.OPTIONAL}
        self.answering = False
        self._cmd = MotorCommand()
        self._pub = self.create_publisher(MotorCommand, topics.MOTOR_COMMAND, qos.command_qos())
        self._subs = [self.create_subscription(topics.message_class(t), t, self._callback(t),
                                               _OBSERVE) for t in self.records]
        self.specific_z = []        # (receive time, imu specific force z)
        self.last_height = None     # odometry z [m] of the last message

    def _callback(self, name):
        rec = self.records[name]

        def on_message(msg):
            now = time.monotonic()
            rec.stamps.append(stamp_to_ns(msg.header.stamp))
            rec.received.append(now)
            rec.frames.add(msg.header.frame_id)
            if name == topics.ODOM:
                rec.child_frames.add(msg.child_frame_id)
                self.last_height = msg.pose.pose.position.z
            for problem in contract.value_problems(name, msg):
                rec.add_problem(problem)
            if name == topics.IMU:
                self.specific_z.append((now, msg.linear_acceleration.z))
            if name == topics.ODOM and self.answering:
                self.command(rec.stamps[-1], self.hover_pwm)
        return on_message

    def command(self, stamp_ns, pwm):
        """Publish ``pwm`` on all four motors stamped ``stamp_ns``."""
        fill_command(self._cmd, stamp_ns, np.full(4, pwm, dtype=np.float32))
        self._pub.publish(self._cmd)

    def endpoints(self):
        """Return the publishers of the driver topics and the subscriptions of motors/command."""
        def info(items):
            me = self.get_name()
            return [contract.Endpoint(f'{i.node_namespace.rstrip("/")}/{i.node_name}',
                                      i.topic_type,
                                      _policy_name(i.qos_profile.reliability),
                                      _policy_name(i.qos_profile.durability))
                    for i in items if i.node_name != me]
        ns = self.get_namespace()
        pubs = {t: info(self.get_publishers_info_by_topic(topics.resolve(ns, t)))
                for t in self.records}
        subs = info(self.get_subscriptions_info_by_topic(topics.resolve(ns, topics.MOTOR_COMMAND)))
        return pubs, subs


def _spin_for(ex, seconds, until=None):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)
        if until is not None and until():
            return True
    return False


def _reset_sim(node, ex):
    from uav_msgs.srv import ResetEpisode
    client = node.create_client(ResetEpisode, topics.SRV_RESET)
    if not client.wait_for_service(timeout_sec=node.discovery_s):
        return False
    future = client.call_async(ResetEpisode.Request())
    ex.spin_until_future_complete(future, timeout_sec=10.0)
    return future.done()


def _nan_check(node, ex):
    odom = node.records[topics.ODOM]
    if not odom.stamps:
        return contract.Check('nan_command', None, 'no odometry to answer')
    node.answering = False
    _spin_for(ex, 0.2)
    before, last = len(odom.stamps), odom.stamps[-1]
    node.command(last, float('nan'))
    if node.mode == qos.LOCKSTEP:
        if _spin_for(ex, 0.5, until=lambda: len(odom.stamps) > before):
            return contract.Check('nan_command', False, 'the sim stepped on a NaN command')
        node.command(last, node.hover_pwm)
        if not _spin_for(ex, 3.0, until=lambda: len(odom.stamps) > before):
            return contract.Check('nan_command', False, 'no step after the valid command that '
                                  'followed the NaN one')
        return contract.Check('nan_command', True, 'refused (no step), the next valid command '
                              'stepped')
    _spin_for(ex, 0.5)
    grew = len(odom.stamps) > before
    finite = not odom.problems
    ok = grew and finite
    return contract.Check('nan_command', ok, 'kept publishing finite state' if ok else
                          'stopped publishing' if not grew else 'state became non-finite')


def _timeout_check(node, ex):
    if node.mode == qos.LOCKSTEP:
        return contract.Check('command_timeout', None, 'lock-step waits for each command')
    if node.hover_pwm <= 0 or not node.specific_z:
        return contract.Check('command_timeout', None, 'hover_pwm 0: no commands sent')
    if node.count_services(topics.resolve(node.get_namespace(), topics.SRV_RESET)):
        _reset_sim(node, ex)        # a sim: back in the air (it may have landed meanwhile)
    elif node.last_height is not None and node.last_height < 0.1:
        return contract.Check('command_timeout', None, 'the vehicle is on the ground: a motor '
                              'cut cannot be seen in its IMU (run it in the air, or a sim)')
    node.answering = True
    _spin_for(ex, 1.0)
    held = [z for _, z in node.specific_z[-10:]]
    level = float(np.median(held))
    node.answering = False
    stopped = time.monotonic()
    n = len(node.specific_z)
    limit = node.timeout_s

    def cut():
        return any(z < 0.8 * level for _, z in node.specific_z[n:])
    if not _spin_for(ex, limit + 0.5, until=cut):
        return contract.Check('command_timeout', False, f'specific force z still {level:.2f} '
                              f'm/s^2 {limit + 0.5:.1f} s after the last command')
    at = next(t for t, z in node.specific_z[n:] if z < 0.8 * level)
    return contract.Check('command_timeout', at - stopped <= limit + 0.2,
                          f'motors cut {at - stopped:.2f} s after the last command (specific '
                          f'force z {level:.2f} -> below {0.8 * level:.2f} m/s^2)')


def check(node):
    """Run every check; print the table; return the exit code (0 all pass, 1 a failure)."""
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    results = []
    odom = node.records[topics.ODOM]
    if node.mode == qos.LOCKSTEP:
        if not _reset_sim(node, ex):
            results.append(contract.Check('reset', False, f'no {topics.SRV_RESET} service '
                                          f'within {node.discovery_s:g} s'))
        node.answering = node.hover_pwm > 0
        _spin_for(ex, node.discovery_s, until=lambda: bool(odom.stamps))
        if odom.stamps:
            node.command(odom.stamps[-1], node.hover_pwm)
    else:
        _spin_for(ex, node.discovery_s, until=lambda: bool(odom.stamps))
        node.answering = node.hover_pwm > 0
    _spin_for(ex, node.duration_s)
    pubs, subs = node.endpoints()
    results += [contract.check_topics(pubs, subs), contract.check_qos(pubs, subs, node.mode),
                contract.check_rates(node.records, node.min_rate_hz),
                contract.check_stamps(node.records, node.mode),
                contract.check_frames(node.records), contract.check_values(node.records),
                _nan_check(node, ex), _timeout_check(node, ex)]
    ex.remove_node(node)
    ex.shutdown(timeout_sec=0.0)   # before the node goes: no executor outlives it
    width = max(len(r.name) for r in results)
    lines = [f'contract check of {node.get_namespace()} ({node.mode}):']
    lines += [f'  {r.name:<{width}}  {r.result}  {r.detail}' for r in results]
    failed = [r.name for r in results if r.ok is False]
    lines.append(f'contract check: {sum(r.ok is True for r in results)} passed, '
                 f'{len(failed)} failed{" (" + ", ".join(failed) + ")" if failed else ""}, '
                 f'{sum(r.ok is None for r in results)} skipped')
    print('\n'.join(lines), flush=True)
    return 1 if failed else 0


def main(args=None):
    """Entry point of ``ros2 run uav_common contract_check``."""
    result = {}
    code = run_node(ContractCheck, args=args, spin=lambda n: result.__setitem__('code', check(n)))
    return result.get('code', code)


if __name__ == '__main__':
    sys.exit(main())
