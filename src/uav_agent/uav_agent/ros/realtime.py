"""Real-time mode of the ``policy`` and ``pid`` nodes: fly any driver that keeps the contract.

Nothing here waits for the vehicle and nothing resets it (real hardware cannot teleport): no
``sim/reset``, no ``/clock`` needed. The rules (README, "Driving hardware"):

- Subscriptions are best-effort (depth 5), so they match best-effort and reliable publishers
  alike; the command publisher is reliable (it matches both kinds of subscriber).
- Each new ``odom`` message is a control step; as soon as the other required topics brought
  same-time data (or ``sync_wait_s`` passed) and all are fresh
  (:class:`uav_common.realtime.LatestObservation`), the policy answers it with a
  ``motors/command`` stamped like it, so the agent commands at the driver's odometry rate.
- Watchdog: while a required topic is missing or older than ``stale_after_s`` the node
  publishes nothing (it logs once, naming the topics; in flight at the latest when it gives up
  an odometry, so a gap that withholds even one command is logged and ends the episode), so
  the driver's own command timeout cuts the motors; when observations come back the policy
  starts a new episode (integrators and observation history cleared).
- Episodes: the driver's ``status.episode_id`` when it publishes one (a sim); otherwise one
  flight is one episode.
- Latency: receive of the odometry -> publish of its command (steady clock) and, where the
  stamps and the node's clock share a time base (``use_sim_time:=false`` with a driver stamping
  system time, or a sim's ``/clock``), stamp -> publish; p50/p95 logged every
  ``report_every_s`` and at exit.
"""
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from uav_common import qos, topics
from uav_common.convert import fill_command
from uav_common.realtime import LatencyStats, LatestObservation

#: QoS of the real-time subscriptions: best-effort matches every publisher
SUBSCRIPTION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                              reliability=ReliabilityPolicy.BEST_EFFORT)


class RealtimeRunner:
    """Subscriptions, watchdog and command publisher around one policy (module doc)."""

    def __init__(self, node, policy, required, settings, report_every_s=10.0):
        """Subscribe, start the watchdog and the sync poll, warm the policy up.

        ``policy``: reset(state) / act(state) -> PWM (4,) (uav_agent.evaluation.protocol);
        ``settings``: :class:`uav_agent.ros.params.RealtimeSettings`.
        """
        from uav_msgs.msg import MotorCommand
        self.node = node
        self.policy = policy
        policy.warm_up()
        self.latest = LatestObservation(required, settings.stale_after_s, settings.target,
                                        settings.sync_wait_s)
        self.receive_to_publish = LatencyStats()
        self.stamp_to_publish = LatencyStats()
        self._cmd = MotorCommand()
        self._last = np.zeros(4, dtype=np.float32)
        self._pwm = np.zeros(4, dtype=np.float32)
        self._episode = None
        self._stale_logged = ()
        self._pub = node.create_publisher(MotorCommand, topics.MOTOR_COMMAND, qos.command_qos())
        self._subs = [node.create_subscription(topics.message_class(t), t, self._callback(t),
                                               SUBSCRIPTION_QOS)
                      for t in self.latest.topics]
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        node.create_timer(min(0.1, settings.stale_after_s / 2), self._watchdog, clock=steady)
        # the sync-wait poll runs only while an odometry waits (no 400 Hz timer in between)
        self._poll_timer = None
        if settings.sync_wait_s > 0:
            self._poll_timer = node.create_timer(max(0.001, settings.sync_wait_s / 2),
                                                 self._poll, clock=steady)
            self._poll_timer.cancel()
        if report_every_s > 0:
            node.create_timer(report_every_s, self.report, clock=steady)
        node.get_logger().info(
            f'real-time: answering each odom when {list(required)} are fresh (< '
            f'{settings.stale_after_s:.2f} s), waiting up to {settings.sync_wait_s * 1e3:.1f} '
            f'ms for same-time data; default target {list(self.latest.default_target)}')

    def _callback(self, topic):
        def on_message(msg):
            now = time.monotonic()
            state = self.latest.add(topic, msg, now, last_command=self._last)
            if state is not None:
                self._answer(state)
            elif self._poll_timer is not None and self.latest.waiting:
                if self._poll_timer.is_canceled():
                    self._poll_timer.reset()
        return on_message

    def _poll(self):
        now = time.monotonic()
        dropped = self.latest.incomplete
        state = self.latest.poll(now, last_command=self._last)
        if state is not None:
            self._answer(state)
        elif self.latest.incomplete > dropped and self.latest.answered:
            # an odometry given up as stale mid-flight: logged (and the episode ended) now,
            # not at the watchdog's next tick, which a short gap could fall between
            self._watchdog(now)
        if not self.latest.waiting:
            self._poll_timer.cancel()

    def _answer(self, state):
        episode = state.episode_id
        if self._episode is None or episode != self._episode:
            self._episode = episode
            self.policy.reset(state)
            self.node.get_logger().info(f'episode {episode}: first command at position '
                                        f'{np.round(state.position, 3).tolist()}')
        pwm = self.policy.act(state)
        if not np.all(np.isfinite(pwm)):
            # never send a non-finite command (the driver would refuse it anyway)
            self.node.get_logger().error(f'policy gave a non-finite command {pwm}; nothing sent',
                                         throttle_duration_sec=5.0)
            return
        np.clip(pwm, 0.0, 100.0, out=self._pwm)
        fill_command(self._cmd, state.stamp_ns, self._pwm)
        self._pub.publish(self._cmd)
        self._last[:] = self._pwm
        # from the odometry's arrival: includes any wait for same-time data
        self.receive_to_publish.add(time.monotonic() - self.latest.last_trigger_at)
        now_ns = self.node.get_clock().now().nanoseconds
        if now_ns > 0:
            self.stamp_to_publish.add((now_ns - state.stamp_ns) * 1e-9)

    def _watchdog(self, now=None):
        stale = self.latest.stale(time.monotonic() if now is None else now)
        if stale and stale != self._stale_logged:
            # once per change of what is missing, not per tick
            self._stale_logged = stale
            what = 'waiting for' if self.latest.answered == 0 else 'stale observations:'
            self.node.get_logger().warn(
                f'{what} {list(stale)} (none within {self.latest.stale_after_s:.2f} s): '
                f'publishing nothing, the driver\'s command timeout cuts the motors')
            if self.latest.answered:
                self._episode = None    # the next complete observation starts a new episode
        elif not stale and self._stale_logged:
            self._stale_logged = ()
            self.node.get_logger().info('observations are fresh')

    def report(self, logger=None):
        """Log the command count and latencies (p50 / p95) (to ``logger``, default the node's)."""
        lat = self.receive_to_publish.describe('latency receive->publish')
        stamp = self.stamp_to_publish.describe('stamp->publish')
        (logger or self.node.get_logger()).info(
            f'real-time: {self.latest.answered} commands ({self.latest.waited} after the sync '
            f'wait), {self.latest.incomplete} incomplete observations; {lat}; {stamp}')


def run(node, policy, required, settings):
    """Spin ``node`` with a :class:`RealtimeRunner` until shutdown; log the latencies; 0."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    runner = RealtimeRunner(node, policy, required, settings)
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    try:
        while rclpy.ok(context=node.context):
            ex.spin_once(timeout_sec=0.5)
    finally:
        # after Ctrl-C the context is gone: a logger without the node's rosout publisher
        runner.report(rclpy.logging.get_logger(node.get_logger().name))
        ex.remove_node(node)
        ex.shutdown(timeout_sec=0.0)   # before the node goes: no executor outlives it
    return 0
