"""Recorder on the real graph: a lock-step run of sim_node, recorded, then read with rosbags."""
import signal
import time

import numpy as np
import pytest

from conftest import ROOT
from uav_common import qos, topics
from uav_common.convert import fill_command, fill_reset_request, stamp_to_ns

SIM_EXE = ROOT / 'install' / 'uav_sim' / 'lib' / 'uav_sim' / 'sim_node'
NS = 'bagsim'
EPISODES, STEPS = 2, 40
HOVER = 9.0079

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(not SIM_EXE.exists(),
                                 reason=f'sim node not built yet ({SIM_EXE} missing)')]


def _types():
    from geometry_msgs.msg import PointStamped, PoseStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import CameraInfo, Image, Imu
    from uav_msgs.msg import RangeArray, VehicleStatus
    return {topics.ODOM: Odometry, topics.POSE: PoseStamped, topics.IMU: Imu,
            topics.RANGE: RangeArray, topics.STATUS: VehicleStatus,
            topics.TARGET: PointStamped, topics.CAMERA_FRONT_IMAGE: Image,
            topics.CAMERA_FLOOR_IMAGE: Image, topics.CAMERA_FRONT_INFO: CameraInfo,
            topics.CAMERA_FLOOR_INFO: CameraInfo}


class LockstepDriver:
    """Agent stand-in: waits for every step topic of stamp t, answers with a hover command."""

    def __init__(self, node, names):
        from rclpy.executors import SingleThreadedExecutor
        from uav_msgs.msg import MotorCommand
        from uav_msgs.srv import ResetEpisode
        self.node, self.names = node, list(names)
        self.seen = {}                   # stamp -> topics received
        self.sent = []                   # stamps of the commands sent
        types = _types()
        for name in self.names:
            node.create_subscription(types[name], topics.resolve(NS, name),
                                     lambda m, n=name: self.seen.setdefault(
                                         stamp_to_ns(m.header.stamp), []).append(n),
                                     qos.sensor_qos(qos.LOCKSTEP))
        self.pub = node.create_publisher(MotorCommand, topics.resolve(NS, topics.MOTOR_COMMAND),
                                         qos.command_qos())
        self.reset_client = node.create_client(ResetEpisode, topics.resolve(NS, topics.SRV_RESET))
        self.request = ResetEpisode.Request()
        self.cmd = MotorCommand()
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)

    def spin_until(self, pred, timeout, what):
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > deadline:
                pytest.fail(f'timed out after {timeout} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def complete(self, stamp):
        return len(self.seen.get(stamp, ())) >= len(self.names)

    def episode(self, seed, steps):
        assert self.reset_client.wait_for_service(timeout_sec=30.0), 'no sim/reset service'
        future = self.reset_client.call_async(fill_reset_request(self.request, seed=seed))
        self.spin_until(future.done, 30.0, 'sim/reset response')
        assert future.result().success, future.result().message
        stamp = stamp_to_ns(future.result().stamp)
        for _ in range(steps):
            self.spin_until(lambda s=stamp: self.complete(s), 30.0, f'step {stamp}')
            self.pub.publish(fill_command(self.cmd, stamp, np.full(4, HOVER)))
            self.sent.append(stamp)
            stamp += 50_000_000
        self.spin_until(lambda s=stamp: self.complete(s), 30.0, f'step {stamp}')


def test_lockstep_run_recorded_and_read_by_rosbags(spawn, ros_node, tmp_path):
    from rosbags.highlevel import AnyReader
    from rclpy.duration import Duration
    rec = spawn(['ros2', 'run', 'uav_bag', 'recorder', '--ros-args',
                 '-p', f'output_dir:={tmp_path}', '-p', 'run_name:=sim'])
    rec.wait_line('recording to', 30)
    sim = spawn(['ros2', 'run', 'uav_sim', 'sim_node', '--ros-args', '-r', f'__ns:=/{NS}',
                 '-p', 'cameras:=true', '-p', 'seed:=1'])
    sim.wait_line('sim ready', 90)
    names = list(topics.STEP_TOPICS) + list(topics.CAMERA_TOPICS)
    driver = LockstepDriver(ros_node('bag_lockstep'), names)
    for name in names + [topics.MOTOR_COMMAND]:
        rec.wait_line(f'recording {topics.resolve(NS, name)} ', 30)
    rec.wait_line(f'recording {topics.CLOCK} ', 30)
    driver.spin_until(lambda: driver.pub.get_subscription_count() >= 2, 30, 'command matches')
    driver.spin_until(lambda: all(driver.node.count_publishers(topics.resolve(NS, n)) > 0
                                  and driver.node.count_subscribers(topics.resolve(NS, n)) >= 2
                                  for n in names), 30, 'sim publishers, driver and recorder')
    for episode in range(EPISODES):
        driver.episode(episode, STEPS)
    assert driver.pub.wait_for_all_acked(Duration(seconds=10))
    stamps = sorted(driver.seen)
    assert len(stamps) == EPISODES * (STEPS + 1)
    time.sleep(0.5)  # the last step's messages reach the recorder's queues
    rec.signal(signal.SIGINT)
    assert rec.wait(30) == 0, rec.output
    sim.signal(signal.SIGINT)

    types = _types()
    expected = {topics.resolve(NS, n): f'{types[n].__module__.split(".")[0]}/msg/'
                                       f'{types[n].__name__}' for n in names}
    expected[topics.resolve(NS, topics.MOTOR_COMMAND)] = 'uav_msgs/msg/MotorCommand'
    expected[topics.CLOCK] = 'rosgraph_msgs/msg/Clock'
    with AnyReader([tmp_path / 'sim']) as reader:
        listed = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
        for topic, type_name in expected.items():
            assert listed.get(topic) == type_name, topic
        got, last = {}, 0
        for conn, log_time, raw in reader.messages():
            assert log_time >= last
            last = log_time
            msg = reader.deserialize(raw, conn.msgtype)  # every message decodes
            if conn.topic == topics.CLOCK:
                got.setdefault(conn.topic, []).append(msg.clock.sec * 10**9 + msg.clock.nanosec)
            elif conn.topic in expected:
                got.setdefault(conn.topic, []).append(
                    msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    assert counts[topics.resolve(NS, topics.CAMERA_FRONT_IMAGE)] == len(stamps)
    for name in names:  # every step topic once per step, nothing dropped, in order
        assert got[topics.resolve(NS, name)] == stamps, name
    assert got[topics.resolve(NS, topics.MOTOR_COMMAND)] == driver.sent
    # /clock precedes each step; the sim also published one before the recorder matched it
    assert [c for c in got[topics.CLOCK] if c in set(stamps)] == stamps
