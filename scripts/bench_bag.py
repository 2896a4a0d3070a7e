#!/usr/bin/env python3
"""Benchmark of the MCAP recorder: throughput, lock-step slowdown, bag size per 1,000 steps.

Run after ``source env.sh``::

    python scripts/bench_bag.py [--steps N] [--camera-steps N] [--rounds N] [--no-sim]

Prints (1) the core writer's throughput in this process, (2) the recorder node's throughput
(messages/s, MB/s) on a burst of small messages and of 64x64 rgb8 images from this process,
(3) the lock-step rate of sim_node driven by an agent stand-in in this process, alternating runs
without and with the recorder in one sim process (the slowdown compares the medians), and
(4) the bag size per 1,000 lock-step steps without and with cameras. Runs in a private network
namespace and a DDS domain of its own when it can, so no other graph is recorded.
"""
import argparse
import os
from pathlib import Path
import random
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

ROOT = Path(__file__).resolve().parents[1]
SIM_EXE = ROOT / 'install' / 'uav_sim' / 'lib' / 'uav_sim' / 'sim_node'
NS = 'benchsim'
HOVER = 9.0079


class Proc:
    """A child process whose output is collected in the background."""

    def __init__(self, argv):
        from uav_common.process import die_with_parent
        self.argv = argv
        self.popen = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, start_new_session=True,
                                      preexec_fn=die_with_parent)
        self.lines = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self):
        for raw in iter(self.popen.stdout.readline, b''):
            self.lines.append(raw.decode('utf-8', 'replace').rstrip())

    def wait_line(self, text, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in list(self.lines)):
                return
            if self.popen.poll() is not None:
                break
            time.sleep(0.02)
        raise RuntimeError(f'{self.argv[:4]}: no {text!r} within {timeout} s; output:\n'
                           + '\n'.join(self.lines[-30:]))

    def stop(self, timeout=30):
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGINT)
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.popen.pid, signal.SIGKILL)
            return self.popen.wait()


def recorder(out_dir, run, *params):
    argv = ['ros2', 'run', 'uav_bag', 'recorder', '--ros-args', '-p', f'output_dir:={out_dir}',
            '-p', f'run_name:={run}']
    for p in params:
        argv += ['-p', p]
    proc = Proc(argv)
    proc.wait_line('recording to', 30)
    return proc


def cpu_seconds(pid):
    """User + system CPU time of process ``pid`` [s] (Linux /proc)."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def bench_core_writer(tmp):
    """In-process BagWriter throughput on a lock-step-like message mix and on images."""
    from rclpy.serialization import serialize_message
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Image, Imu
    from uav_msgs.msg import MotorCommand, RangeArray
    from uav_bag import BagWriter, WriterConfig
    img = Image()
    img.height = img.width = 64
    img.encoding, img.step = 'rgb8', 192
    img.data = bytes(random.Random(0).getrandbits(8) for _ in range(64 * 64 * 3))
    mix = [('/o', 'nav_msgs/msg/Odometry', serialize_message(Odometry())),
           ('/i', 'sensor_msgs/msg/Imu', serialize_message(Imu())),
           ('/r', 'uav_msgs/msg/RangeArray', serialize_message(RangeArray())),
           ('/m', 'uav_msgs/msg/MotorCommand', serialize_message(MotorCommand()))]
    for label, items, n in (('step mix', mix, 50000),
                            ('64x64 rgb8 images', [('/img', 'sensor_msgs/msg/Image',
                                                    serialize_message(img))], 3000)):
        w = BagWriter(os.path.join(tmp, f'core_{len(items)}'), 'core', WriterConfig())
        handles = [(w.add_topic(t, ty), d) for t, ty, d in items]
        payload = 0
        t0 = time.perf_counter()
        for k in range(n):
            h, d = handles[k % len(handles)]
            w.write(h, d, 1_000_000_000 + k)
            payload += len(d)
        w.close()
        dt = time.perf_counter() - t0
        print(f'core writer, {label:<18}: {n / dt:10.0f} msg/s  {payload / dt / 1e6:8.1f} MB/s '
              f'(zstd, {n} messages)')


def bench_recorder_node(tmp):
    """Recorder process throughput on bursts published from this process."""
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    from uav_msgs.msg import MotorCommand
    from rclpy.serialization import serialize_message
    from uav_bag import bag_info, BagReader
    rclpy.init()
    node = rclpy.create_node('bench_bag_pub')
    img = Image()
    img.height = img.width = 64
    img.encoding, img.step = 'rgb8', 192
    img.data = bytes(64 * 64 * 3)
    try:
        for label, cls, msg, n in (('MotorCommand', MotorCommand, MotorCommand(), 20000),
                                   ('64x64 rgb8 Image', Image, img, 3000)):
            run = f'node_{cls.__name__}'
            # a reader queue as deep as the burst: the figure is what the recorder can take
            rec = recorder(tmp, run, "include:=['/bench/.*']", f'queue_depth:={n}')
            pub = node.create_publisher(cls, '/bench/burst', QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=n,
                reliability=ReliabilityPolicy.RELIABLE))
            deadline = time.monotonic() + 30
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.02)
            time.sleep(0.5)
            cpu0, t0 = cpu_seconds(rec.popen.pid), time.perf_counter()
            for _ in range(n):
                pub.publish(msg)
            pub.wait_for_all_acked(Duration(seconds=60))
            cpu1 = cpu_seconds(rec.popen.pid)
            while True:  # until the recorder is idle again: it has taken everything
                time.sleep(0.3)
                cpu2 = cpu_seconds(rec.popen.pid)
                if cpu2 - cpu1 < 0.02:
                    break
                cpu1 = cpu2
            wall = time.perf_counter() - t0 - 0.3
            rec.stop()
            node.destroy_publisher(pub)
            bag = os.path.join(tmp, run)
            count = sum(1 for _ in BagReader(bag).raw_messages(['/bench/burst']))
            info = bag_info(bag)
            size = len(msg.data) if hasattr(msg, 'data') else len(serialize_message(msg))
            cpu = cpu1 - cpu0
            print(f'recorder node, {label:<17}: {count / cpu:8.0f} msg/s '
                  f'{count * size / cpu / 1e6:7.1f} MB/s per CPU second (wall '
                  f'{count / wall:6.0f} msg/s); recorded {count} of {n}, file '
                  f'{info.size_bytes / 1e6:.2f} MB')
    finally:
        node.destroy_node()
        rclpy.shutdown()


class Driver:
    """Agent stand-in: waits for all step topics of stamp t, publishes the command stamped t."""

    def __init__(self, node, names):
        from rclpy.executors import SingleThreadedExecutor
        from uav_msgs.msg import MotorCommand
        from uav_msgs.srv import ResetEpisode
        from uav_common import qos, topics
        from uav_common.convert import stamp_to_ns
        self.node, self.names = node, names
        self.count = {}
        for name in names:
            cls = _types()[name]
            node.create_subscription(cls, topics.resolve(NS, name),
                                     lambda m: self._on(stamp_to_ns(m.header.stamp)),
                                     qos.sensor_qos(qos.LOCKSTEP))
        self.pub = node.create_publisher(MotorCommand, topics.resolve(NS, topics.MOTOR_COMMAND),
                                         qos.command_qos())
        self.reset = node.create_client(ResetEpisode, topics.resolve(NS, topics.SRV_RESET))
        self.request = ResetEpisode.Request()
        self.cmd = MotorCommand()
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)

    def _on(self, stamp):
        self.count[stamp] = self.count.get(stamp, 0) + 1

    def spin_until(self, pred, timeout, what):
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > deadline:
                raise RuntimeError(f'timed out waiting for {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def run(self, steps, seed=0):
        """Reset, then ``steps`` lock-step steps; returns steps/s."""
        import numpy as np
        from uav_common.convert import fill_command, fill_reset_request, stamp_to_ns
        assert self.reset.wait_for_service(timeout_sec=30.0)
        for _ in range(6):  # a request sent before the service matched us is lost: resend
            future = self.reset.call_async(fill_reset_request(self.request, seed=seed))
            try:
                self.spin_until(future.done, 5, 'reset')
                break
            except RuntimeError:
                self.reset.remove_pending_request(future)
        stamp = stamp_to_ns(future.result().stamp)
        pwm = np.full(4, HOVER)
        need = len(self.names)
        t0 = time.perf_counter()
        for _ in range(steps):
            self.spin_until(lambda s=stamp: self.count.get(s, 0) >= need, 30, f'step {stamp}')
            self.pub.publish(fill_command(self.cmd, stamp, pwm))
            stamp += 50_000_000
        self.spin_until(lambda s=stamp: self.count.get(s, 0) >= need, 30, f'step {stamp}')
        return steps / (time.perf_counter() - t0)


def _types():
    from geometry_msgs.msg import PointStamped, PoseStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import CameraInfo, Image, Imu
    from uav_msgs.msg import RangeArray, VehicleStatus
    from uav_common import topics
    return {topics.ODOM: Odometry, topics.POSE: PoseStamped, topics.IMU: Imu,
            topics.RANGE: RangeArray, topics.STATUS: VehicleStatus,
            topics.TARGET: PointStamped, topics.CAMERA_FRONT_IMAGE: Image,
            topics.CAMERA_FLOOR_IMAGE: Image, topics.CAMERA_FRONT_INFO: CameraInfo,
            topics.CAMERA_FLOOR_INFO: CameraInfo}


def bench_lockstep(tmp, steps, cameras, rounds, verbose=False):
    """Steps/s without / with / without the recorder; bag size per 1,000 steps."""
    import rclpy
    from uav_common import topics
    from uav_bag import bag_info
    sim = Proc(['ros2', 'run', 'uav_sim', 'sim_node', '--ros-args', '-r', f'__ns:=/{NS}',
                '-p', f'cameras:={"true" if cameras else "false"}', '-p', 'seed:=1'])
    rclpy.init()
    node = rclpy.create_node('bench_bag_driver')
    label = 'cameras' if cameras else 'no cameras'
    try:
        sim.wait_line('sim ready', 90)
        names = list(topics.STEP_TOPICS) + (list(topics.CAMERA_TOPICS) if cameras else [])
        drv = Driver(node, names)
        drv.spin_until(lambda: drv.pub.get_subscription_count() > 0, 30, 'sim subscriber')
        drv.run(50)  # warm-up
        without, with_rec, rec_cpu, sizes = [drv.run(steps, seed=0)], [], [], []
        for k in range(rounds):  # without, with, without, with, ..., without: same sim process
            run = f'lockstep_{"cam" if cameras else "nocam"}_{k}'
            rec = recorder(tmp, run)
            for name in names:
                rec.wait_line(f'recording {topics.resolve(NS, name)} ', 30)
            drv.spin_until(lambda: all(node.count_subscribers(topics.resolve(NS, n)) >= 2
                                       for n in names), 30, 'recorder subscriptions')
            time.sleep(0.5)
            cpu0 = cpu_seconds(rec.popen.pid)
            with_rec.append(drv.run(steps, seed=2 * k + 1))
            rec_cpu.append(cpu_seconds(rec.popen.pid) - cpu0)
            time.sleep(0.5)
            rec.stop()
            info = bag_info(os.path.join(tmp, run))
            sizes.append(info.size_bytes)
            without.append(drv.run(steps, seed=2 * k + 2))
        base, rec_rate = statistics.median(without), statistics.median(with_rec)
        print(f'lock-step ({label}, {steps} steps x {rounds} rounds): without '
              f'{" ".join(f"{r:.0f}" for r in without)} steps/s, with recorder '
              f'{" ".join(f"{r:.0f}" for r in with_rec)} steps/s -> slowdown of the medians '
              f'{100 * (base / rec_rate - 1):+.1f} %; recorder CPU '
              f'{statistics.median(rec_cpu) / steps * 1000:.2f} s per 1,000 steps')
        print(f'bag size ({label}): {statistics.median(sizes) / steps * 1000 / 1e6:.3f} MB per '
              f'1,000 steps (zstd, {info.message_count} messages in the last bag)')
        if verbose:
            for t in info.topics.values():
                print(f'    {t.name:<40} {t.type:<34} {t.message_count:6d}')
    finally:
        node.destroy_node()
        rclpy.shutdown()
        sim.stop()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=1000, help='lock-step steps per phase')
    parser.add_argument('--camera-steps', type=int, default=500,
                        help='lock-step steps per phase with cameras')
    parser.add_argument('--rounds', type=int, default=3,
                        help='with-recorder runs, each between two runs without')
    parser.add_argument('--verbose', action='store_true', help='per-topic counts of the bags')
    parser.add_argument('--no-sim', action='store_true', help='skip the lock-step part')
    args = parser.parse_args()
    from uav_common.dds_profile import require_profile
    require_profile('bench_bag')
    if os.geteuid() == 0 and not os.environ.get('UAV_IN_NETNS') and shutil.which('unshare'):
        # as scripts/run_tests.sh: a private network namespace (only lo), so no other graph on
        # this machine (other benchmarks, a running training) is recorded or competes on DDS
        os.execvp('unshare', ['unshare', '-n', 'env', 'UAV_IN_NETNS=1', 'bash', '-c',
                              'ip link set lo up && exec "$0" "$@"', sys.executable,
                              *sys.argv])
    os.environ['ROS_DOMAIN_ID'] = str(random.randint(100, 200))  # a domain of its own
    print(f'machine: {os.cpu_count()} CPUs, {os.uname().machine}, load {os.getloadavg()[0]:.1f}')
    with tempfile.TemporaryDirectory() as tmp:
        bench_core_writer(tmp)
        bench_recorder_node(tmp)
        if args.no_sim or not SIM_EXE.exists():
            print(f'lock-step: skipped ({"--no-sim" if args.no_sim else f"{SIM_EXE} missing"})')
            return
        bench_lockstep(tmp, args.steps, cameras=False, rounds=args.rounds,
                       verbose=args.verbose)
        bench_lockstep(tmp, args.camera_steps, cameras=True, rounds=args.rounds,
                       verbose=args.verbose)


if __name__ == '__main__':
    main()
