"""A stand-in hardware driver written only against the README's topic contract (no uav_sim).

Run as its own process: ``python tests/standin_driver.py --out result.json [options]
--ros-args -r __ns:=/uav``. Like a real flight controller it has its own dynamics (a rigid-body
quadrotor integrated here, with the thesis airframe's datasheet numbers), runs a wall-clock
loop at ``--rate`` Hz that never waits for the agent, stamps with system time, publishes
best-effort sensors, no ``/clock``, no ``sim/reset``, no ``status``, no ``target``. The vehicle
is held still at ``--start`` until the first command arrives; after ``--command-timeout`` s
without a command the motors are off (zero thrust: on hardware PWM 0 is no thrust). After
``--duration`` s from the first command it writes ``--out`` (JSON: trajectory, command counts,
round-trip latencies) and exits 0.

Faults, for the contract kit's tests: ``--sensor-qos reliable``, ``--omit TOPIC``,
``--command-durability transient_local`` (a command subscription no agent can match),
``--imu-stamp-offset S`` (imu stamped S seconds off odom), ``--frame-id NAME`` (odom and pose
frame), ``--rate HZ`` (too low), ``--command-timeout S`` (too long), ``--nan-command apply`` (a
NaN command is flown instead of refused). For the agent's watchdog: ``--drop TOPIC --drop-at S
--drop-for S`` stops publishing TOPIC for ``--drop-for`` s from ``--drop-at`` s after the first
command (then it comes back).
"""
import argparse
import json
import math
import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# the thesis airframe's datasheet (what a driver author would have): mass, inertia, geometry,
# thrust curve T = a2 pwm^2 + a1 pwm + a0 per rotor [N], reaction torque per pwm
MASS = 0.10
INERTIA = np.array([5.217e-3, 6.959e-3, 1.126e-2])
ARM = 0.178
A2, A1, A0 = 1.5618e-4, 1.0395e-2, 0.13894
YAW_COEFF = 0.001
YAW_SIGNS = np.array([-1.0, 1.0, -1.0, 1.0])
G = 9.81
# motors 1 FL, 2 FR, 3 RR, 4 RL in base_link FLU
ROTORS = ARM / math.sqrt(2.0) * np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])
SUBSTEPS = 12


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _quat_xyzw(rot):
    tr = rot[0, 0] + rot[1, 1] + rot[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return ((rot[2, 1] - rot[1, 2]) / s, (rot[0, 2] - rot[2, 0]) / s,
                (rot[1, 0] - rot[0, 1]) / s, 0.25 * s)
    i = int(np.argmax(np.diag(rot)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1.0 + rot[i, i] - rot[j, j] - rot[k, k]) * 2
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (rot[j, i] + rot[i, j]) / s
    q[k] = (rot[k, i] + rot[i, k]) / s
    q[3] = (rot[k, j] - rot[j, k]) / s
    return tuple(q)


class Body:
    """Rigid-body quadrotor: position/velocity in world ENU, attitude R body->world, rates FLU."""

    def __init__(self, start):
        self.p = np.array(start, dtype=np.float64)
        self.v = np.zeros(3)
        self.rot = np.eye(3)
        self.w = np.zeros(3)
        self.acc = np.zeros(3)

    def step(self, pwm, dt, motors_on):
        """Integrate ``dt`` [s] with ``pwm`` (4,) held (semi-implicit Euler, 12 substeps)."""
        h = dt / SUBSTEPS
        if motors_on:
            thrust = (A2 * pwm + A1) * pwm + A0
            torque = np.array([ROTORS[:, 1] @ thrust, -ROTORS[:, 0] @ thrust,
                               YAW_COEFF * (YAW_SIGNS @ pwm)])
        else:
            thrust = np.zeros(4)
            torque = np.zeros(3)
        for _ in range(SUBSTEPS):
            self.acc = self.rot @ np.array([0.0, 0.0, thrust.sum() / MASS]) - [0.0, 0.0, G]
            self.v = self.v + self.acc * h
            self.p = self.p + self.v * h
            w_dot = (torque - np.cross(self.w, INERTIA * self.w)) / INERTIA
            self.w = self.w + w_dot * h
            angle = np.linalg.norm(self.w) * h
            if angle > 0:
                k = _skew(self.w / np.linalg.norm(self.w))
                self.rot = self.rot @ (np.eye(3) + math.sin(angle) * k
                                       + (1 - math.cos(angle)) * k @ k)
        u, _, vt = np.linalg.svd(self.rot)
        self.rot = u @ vt
        if self.p[2] < 0.0:      # the floor: the vehicle lies on it
            self.p[2] = 0.0
            self.v[:] = 0.0
            self.w[:] = 0.0


class StandinDriver(Node):
    """The driver node (module doc)."""

    def __init__(self, opts):
        super().__init__('standin_driver')
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu
        from uav_msgs.msg import MotorCommand
        self.opts = opts
        rel = (ReliabilityPolicy.RELIABLE if opts.sensor_qos == 'reliable'
               else ReliabilityPolicy.BEST_EFFORT)
        sensor = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=rel)
        self.body = Body(opts.start)
        self.pub = {}
        for name, kind in (('odom', Odometry), ('pose', PoseStamped), ('imu', Imu)):
            if name not in opts.omit:
                self.pub[name] = self.create_publisher(kind, name, sensor)
        cmd_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL
                                         if opts.command_durability == 'transient_local'
                                         else DurabilityPolicy.VOLATILE))
        self.create_subscription(MotorCommand, 'motors/command', self._on_command, cmd_qos)
        self.msgs = {'odom': Odometry(), 'pose': PoseStamped(), 'imu': Imu()}
        self.pwm = np.zeros(4)
        self.last_cmd_at = None
        self.first_cmd_at = None
        self.sent_at = {}            # stamp ns -> monotonic publish time
        self.latency = []
        self.answered = set()
        self.refused = 0
        self.published = 0
        self.published_after_first = 0
        self.trajectory = []
        self.command_times = []      # receive times of the commands [s after the first]
        self.done = False
        self.create_timer(1.0 / opts.rate, self._tick)

    def _on_command(self, msg):
        now = time.monotonic()
        pwm = np.array(msg.pwm, dtype=np.float64)
        if pwm.shape != (4,) or (not np.all(np.isfinite(pwm))
                                 and self.opts.nan_command == 'refuse'):
            self.refused += 1
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        sent = self.sent_at.get(stamp)
        if sent is not None and stamp not in self.answered:
            self.answered.add(stamp)
            self.latency.append(now - sent)
        self.pwm = np.clip(pwm, 0.0, 100.0)
        self.last_cmd_at = now
        if self.first_cmd_at is None:
            self.first_cmd_at = now
        self.command_times.append(now - self.first_cmd_at)

    def _tick(self):
        now = time.monotonic()
        flying = self.first_cmd_at is not None
        if flying:
            motors_on = now - self.last_cmd_at <= self.opts.command_timeout
            self.body.step(self.pwm, 1.0 / self.opts.rate, motors_on)
            t = now - self.first_cmd_at
            self.trajectory.append([t] + self.body.p.tolist())
            if t >= self.opts.duration:
                self.done = True
                return
        self._publish(flying)

    def _dropped(self, name):
        """Return True while ``--drop`` silences topic ``name``."""
        if name != self.opts.drop or self.first_cmd_at is None:
            return False
        t = time.monotonic() - self.first_cmd_at - self.opts.drop_at
        return 0.0 <= t < self.opts.drop_for

    def _publish(self, flying):
        b = self.body
        stamp = self.get_clock().now().to_msg()
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        q = _quat_xyzw(b.rot)
        odom, pose, imu = self.msgs['odom'], self.msgs['pose'], self.msgs['imu']
        odom.header.stamp = stamp
        odom.header.frame_id = self.opts.frame_id
        odom.child_frame_id = 'base_link'
        pp = odom.pose.pose
        pp.position.x, pp.position.y, pp.position.z = b.p.tolist()
        pp.orientation.x, pp.orientation.y, pp.orientation.z, pp.orientation.w = q
        vb = b.rot.T @ b.v
        tw = odom.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = vb.tolist()
        tw.angular.x, tw.angular.y, tw.angular.z = b.w.tolist()
        pose.header = odom.header
        pose.pose = pp
        off = int(self.opts.imu_stamp_offset * 1e9)
        imu.header.stamp.sec, imu.header.stamp.nanosec = divmod(ns + off, 1_000_000_000)
        imu.header.frame_id = 'base_link'
        imu.orientation = pp.orientation
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = b.w.tolist()
        f = b.rot.T @ (b.acc + [0.0, 0.0, G]) if flying else np.array([0.0, 0.0, G])
        a = imu.linear_acceleration
        a.x, a.y, a.z = f.tolist()
        # the observation is complete once odom and imu are out: the round trip counts from
        # there (pose, which no agent needs, goes last)
        for name in ('odom', 'imu'):
            if name in self.pub and not self._dropped(name):
                self.pub[name].publish(self.msgs[name])
        self.sent_at[ns] = time.monotonic()
        if 'pose' in self.pub and not self._dropped('pose'):
            self.pub['pose'].publish(pose)
        if len(self.sent_at) > 2000:
            for old in sorted(self.sent_at)[:1000]:
                del self.sent_at[old]
        self.published += 1
        if flying:
            self.published_after_first += 1

    def result(self):
        """Return what the test checks (module doc)."""
        lat = np.array(self.latency) if self.latency else np.array([np.nan])
        return {'trajectory': self.trajectory, 'published_after_first': self.published_after_first,
                'answered': len(self.answered), 'refused': self.refused,
                'latency_p50_ms': float(np.percentile(lat, 50) * 1e3),
                'latency_p95_ms': float(np.percentile(lat, 95) * 1e3),
                'latency_ms': [round(x * 1e3, 3) for x in self.latency],
                'command_times': [round(x, 4) for x in self.command_times],
                'final_position': self.body.p.tolist()}


def main():
    """Parse the options, fly until ``--duration`` after the first command, write ``--out``."""
    argv = rclpy.utilities.remove_ros_args(sys.argv)[1:]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out', required=True)
    ap.add_argument('--rate', type=float, default=20.0)
    ap.add_argument('--start', type=float, nargs=3, default=(1.0, -1.0, 1.2))
    ap.add_argument('--duration', type=float, default=20.0)
    ap.add_argument('--command-timeout', type=float, default=0.5)
    ap.add_argument('--sensor-qos', choices=('best_effort', 'reliable'), default='best_effort')
    ap.add_argument('--command-durability', choices=('volatile', 'transient_local'),
                    default='volatile')
    ap.add_argument('--omit', nargs='*', default=())
    ap.add_argument('--imu-stamp-offset', type=float, default=0.0)
    ap.add_argument('--frame-id', default='world')
    ap.add_argument('--nan-command', choices=('refuse', 'apply'), default='refuse')
    ap.add_argument('--drop', default='', help='topic to stop publishing for a while')
    ap.add_argument('--drop-at', type=float, default=0.0)
    ap.add_argument('--drop-for', type=float, default=0.0)
    ap.add_argument('--wait-for-command', type=float, default=120.0)
    opts = ap.parse_args(argv)
    rclpy.init(args=sys.argv)
    node = StandinDriver(opts)
    started = time.monotonic()
    try:
        while rclpy.ok() and not node.done:
            rclpy.spin_once(node, timeout_sec=0.05)
            if node.first_cmd_at is None and time.monotonic() - started > opts.wait_for_command:
                break
    except KeyboardInterrupt:
        pass
    with open(opts.out, 'w') as f:
        json.dump(node.result(), f)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
