"""sim_node in its own process, driven in lock-step (and real-time) by a client in this process."""
import time

import numpy as np
import pytest

from uav_common import qos, topics
from uav_common.convert import fill_command, fill_reset_request, stamp_to_ns
from uav_common.lockstep import required_topics, StepCollector

NS = 'uavtest'
SIM = ['ros2', 'run', 'uav_sim', 'sim_node', '--ros-args', '-r', f'__ns:=/{NS}']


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


class Client:
    """Subscribes to every step topic, records (topic, stamp), calls sim/reset, sends commands."""

    def __init__(self, node, names, mode=qos.LOCKSTEP):
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock
        from uav_msgs.msg import MotorCommand
        from uav_msgs.srv import ResetEpisode
        self.node = node
        self.seen = {}                 # stamp -> list of topics
        self.clock = []
        self.collector = StepCollector(required_topics(images=topics.CAMERA_FRONT_IMAGE
                                                       in names))
        self.states = []
        types = _types()
        for name in names:
            node.create_subscription(types[name], topics.resolve(NS, name),
                                     lambda m, n=name: self._on(n, m), qos.sensor_qos(mode))
        node.create_subscription(Clock, topics.CLOCK,
                                 lambda m: self.clock.append(stamp_to_ns(m.clock)),
                                 qos.clock_qos())
        self.pub = node.create_publisher(MotorCommand, topics.resolve(NS, topics.MOTOR_COMMAND),
                                         qos.command_qos())
        self.reset_client = node.create_client(ResetEpisode, topics.resolve(NS, topics.SRV_RESET))
        self.ResetEpisode = ResetEpisode
        self.cmd = MotorCommand()
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)

    def _on(self, name, msg):
        self.seen.setdefault(stamp_to_ns(msg.header.stamp), []).append(name)
        state = self.collector.add(name, msg, time.monotonic())
        if state is not None:
            self.states.append(state)

    def spin_until(self, pred, timeout, what):
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > deadline:
                pytest.fail(f'timed out after {timeout} s waiting for {what}; missing '
                            f'{self.collector.missing()}')
            self.executor.spin_once(timeout_sec=0.05)

    def reset(self, **kw):
        assert self.reset_client.wait_for_service(timeout_sec=30.0), 'no sim/reset service'
        future = self.reset_client.call_async(fill_reset_request(self.ResetEpisode.Request(),
                                                                 **kw))
        self.spin_until(future.done, 30.0, 'sim/reset response')
        return future.result()

    def send(self, stamp_ns, pwm):
        self.pub.publish(fill_command(self.cmd, stamp_ns, pwm))


@pytest.mark.ros
def test_lockstep_200_steps_every_topic_same_stamp(spawn, ros_node):
    sim = spawn(SIM + ['-p', 'scenario:=SC3', '-p', 'cameras:=true', '-p', 'seed:=3'])
    sim.wait_line('sim ready', timeout=60)
    names = list(topics.STEP_TOPICS) + list(topics.CAMERA_TOPICS)
    client = Client(ros_node('lockstep_client'), names)
    # wait until the sim has matched our subscriptions (reliable, volatile: no late joiners)
    client.spin_until(lambda: all(client.node.count_publishers(topics.resolve(NS, n)) > 0
                                  for n in names), 30.0, 'sim publishers')
    client.spin_until(lambda: client.pub.get_subscription_count() > 0, 30.0, 'sim subscriber')
    hover = 9.0079
    resets = []
    for episode in range(2):
        response = client.reset(seed=episode)
        assert response.success, response.message
        stamp = stamp_to_ns(response.stamp)
        resets.append(stamp)
        for _ in range(100):
            client.spin_until(lambda s=stamp: client.states and
                              client.states[-1].stamp_ns == s, 20.0, f'step stamped {stamp}')
            client.send(stamp, np.full(4, hover))
            stamp += 50_000_000
    client.spin_until(lambda: len(client.states) >= 202, 20.0, 'the last step')
    last = client.states[-1].stamp_ns      # camera_info is not needed for a state: let it arrive
    client.spin_until(lambda: len(client.seen[last]) >= len(names), 20.0, 'camera_info')
    states = client.states
    assert len(states) == 202                         # 2 resets + 200 steps
    stamps = [s.stamp_ns for s in states]
    assert stamps == sorted(set(stamps))              # unique, increasing across the reset
    assert all(b - a == 50_000_000 for a, b in zip(stamps, stamps[1:]))
    assert resets == [stamps[0], stamps[101]]
    assert [s.step for s in states[:3]] == [0, 1, 2] and states[101].step == 0
    assert states[101].episode_id == states[0].episode_id + 1
    for stamp in stamps:                              # every topic exactly once per stamp
        assert sorted(client.seen[stamp]) == sorted(names), stamp
    assert set(client.seen) == set(stamps)
    # /clock (depth 1, may coalesce) carries the world's time: monotonic, reaching the last stamp
    client.spin_until(lambda: last in client.clock, 20.0, '/clock of the last step')
    assert client.clock == sorted(client.clock) and set(client.clock) - {0} <= set(stamps)
    assert states[0].image_front.shape == (64, 64, 3) and states[0].scenario == 'SC3'
    assert client.collector.dropped == 0
    # a command with a wrong stamp is ignored (the sim waits) and reported
    client.send(stamps[-1] - 1, np.full(4, hover))
    sim.wait_line('ignored motors/command', timeout=20)
    client.spin_until(lambda: True, 1.0, '')
    assert len(client.states) == 202
    # a NaN command is rejected, the world does not advance; a valid one then steps it
    client.send(stamps[-1], np.array([9.0, np.nan, 9.0, 9.0]))
    sim.wait_line('motor 2', timeout=20)
    client.send(stamps[-1], np.full(4, hover))
    client.spin_until(lambda: len(client.states) == 203, 20.0, 'step after the NaN')
    assert client.states[-1].stamp_ns == stamps[-1] + 50_000_000
    # nothing arrives: the sim reports the stall
    sim.wait_line('lock-step: no motors/command', timeout=20)
    sim.signal()
    assert sim.wait(20) in (0, -2)


@pytest.mark.ros
def test_reset_refuses_bad_requests(spawn, ros_node):
    sim = spawn(SIM + ['-p', 'rangers:=false'])
    sim.wait_line('sim ready', timeout=60)
    client = Client(ros_node('reset_client'), [topics.STATUS])
    response = client.reset(scenario='SC9')
    assert not response.success and 'SC9' in response.message
    from uav_sim.world import StartState
    response = client.reset(seed=1, scenario='SC2',
                            start=StartState(position=[-3.0, -2.0, 1.5], rpy=[0.0, 0.0, 0.5]),
                            target=[1.0, 2.0, 1.5])
    assert response.success and response.episode_id == 1
    assert (response.target.x, response.target.y, response.target.z) == (1.0, 2.0, 1.5)
    assert abs(response.start_pose.position.x + 3.0) < 1e-12
    sim.signal()
    sim.wait(20)


@pytest.mark.ros
def test_realtime_mode_runs_on_its_own_and_cuts_stale_commands(spawn, ros_node):
    sim = spawn(SIM + ['-p', 'mode:=realtime', '-p', 'real_time_factor:=4.0', '-p',
                       'command_timeout:=0.3', '-p', 'rangers:=false'])
    sim.wait_line('sim ready', timeout=60)
    client = Client(ros_node('rt_client'), [topics.ODOM, topics.STATUS], mode=qos.REALTIME)
    client.spin_until(lambda: len(client.seen) > 10, 30.0, 'real-time steps')
    client.send(0, np.full(4, 50.0))
    sim.wait_line('PWM cut to 0', timeout=20)
    sim.signal()
    sim.wait(20)


def test_config_files_use_declared_parameters_only():
    import yaml
    from uav_sim.node import PARAMETERS
    from conftest import ROOT
    for i in range(4):
        path = ROOT / 'config' / f'sim_sc{i}.yaml'
        params = yaml.safe_load(path.read_text())['/**']['ros__parameters']
        assert set(params) <= set(PARAMETERS), (path, set(params) - set(PARAMETERS))
        assert params['scenario'] == f'SC{i}'
        for key, value in params.items():
            assert type(value) is type(PARAMETERS[key][0]), (path, key)


@pytest.mark.ros
def test_params_file_loads_and_a_typo_fails(spawn):
    from conftest import ROOT
    sim = spawn(SIM + ['--params-file', str(ROOT / 'config' / 'sim_sc2.yaml')])
    sim.wait_line('scenario=SC2', timeout=60)
    assert 'cameras=True' in sim.output
    sim.signal()
    sim.wait(20)
    bad = spawn(SIM + ['-p', 'ray_cont:=8'])
    assert bad.wait(60) == 2, bad.output[-2000:]      # bad input: exit 2, one line
    assert "unknown parameters ['ray_cont']" in bad.output
    assert 'Traceback' not in bad.output


def _line(proc, text, timeout=20):
    """The first output line of ``proc`` holding ``text`` (waits for it)."""
    out = proc.wait_line(text, timeout=timeout)
    return next(line for line in out.splitlines() if text in line)


def _raw_command(stamp_ns, values):
    """CDR bytes of a MotorCommand whose pwm carries ``values`` float32 (any count)."""
    import struct
    from rclpy.serialization import serialize_message
    from uav_msgs.msg import MotorCommand
    good = serialize_message(fill_command(MotorCommand(), stamp_ns, np.zeros(4)))
    return good[:-16] + struct.pack(f'<{len(values)}f', *values)


@pytest.mark.ros
@pytest.mark.parametrize('mode', [qos.LOCKSTEP, qos.REALTIME])
def test_every_command_on_the_wire_is_validated_in_both_modes(spawn, ros_node, mode):
    """Raw CDR with 3 or 5 pwm values and non-finite values are refused naming the field and
    the sender's stamp; out-of-range values are clipped, counted and logged."""
    extra = ['-p', 'real_time_factor:=2.0'] if mode == qos.REALTIME else []
    sim = spawn(SIM + ['-p', f'mode:={mode}', '-p', 'rangers:=false'] + extra)
    sim.wait_line('sim ready', timeout=60)
    client = Client(ros_node(f'wire_{mode}'), [topics.ODOM, topics.STATUS], mode=mode)
    client.spin_until(lambda: client.pub.get_subscription_count() > 0, 30.0, 'sim subscriber')
    stamp = 0
    if mode == qos.LOCKSTEP:
        stamp = stamp_to_ns(client.reset(seed=1).stamp)
    for n, what in ((5, 'got 20 bytes'), (3, 'got 12 bytes')):
        time.sleep(2.1)       # the refusal log is throttled to one line per 2 s
        client.pub.publish(_raw_command(stamp + 7, [9.0] * n))
        line = _line(sim, what)
        assert 'pwm must be exactly 4 float32' in line or 'pwm needs 4 float32' in line
        assert f'stamp {stamp + 7} ns' in line
    client.send(stamp, np.array([9.0, np.inf, 9.0, 9.0]))
    line = _line(sim, 'motor 2' if mode == qos.LOCKSTEP else 'non-finite')
    assert f'stamped {stamp}' in line and 'rejected' in line
    client.send(stamp, np.array([150.0, 9.0, -3.0, 9.0]))
    _line(sim, 'clipped 2 PWM value(s) outside [0, 100]')
    sim.signal()
    sim.wait(20)
