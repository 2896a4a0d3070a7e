"""encoder_node over real DDS: pairs camera images by stamp and publishes codes with that stamp."""
import os
from pathlib import Path
import signal

import numpy as np
import pytest

from conftest import spin_until
from uav_common import topics
from uav_encoder.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
from uav_encoder.encoder import PairEncoder
from uav_encoder.synthetic import synthetic_pair

pytestmark = pytest.mark.ros

WS = Path(os.environ['UAV_WS'])
NODE = WS / 'install' / 'uav_encoder' / 'lib' / 'uav_encoder' / 'encoder_node'
SIM_NODE = WS / 'install' / 'uav_sim' / 'lib' / 'uav_sim' / 'sim_node'


#: a namespace of this test run's own: no image of another process (a node of an earlier test
#: still shutting down, a parallel run) can pair with the test's images or count as unpaired
NS = f'enc{os.getpid()}'


def _start(spawn, *params):
    argv = [NODE, '--ros-args', '-r', f'__ns:=/{NS}',
            '--params-file', WS / 'config' / 'encoder.yaml', '-p', 'use_sim_time:=true']
    for p in params:
        argv += ['-p', p]
    return spawn(argv)


class _Camera:
    """Publishes image pairs into the test namespace and collects its encoder/codes by stamp."""

    def __init__(self, node):
        from sensor_msgs.msg import Image
        from uav_msgs.msg import ImageCodes

        from uav_common.qos import sensor_qos
        self.node = node
        self.Image = Image
        qos = sensor_qos('lockstep')
        self.pubs = [node.create_publisher(Image, topics.resolve(NS, t), qos)
                     for t in (topics.CAMERA_FRONT_IMAGE, topics.CAMERA_FLOOR_IMAGE)]
        self.codes = {}
        self.sub = node.create_subscription(
            ImageCodes, topics.resolve(NS, topics.ENCODER_CODES), self._on_codes, qos)

    def _on_codes(self, msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.codes[stamp] = msg

    def connected(self):
        # matched endpoints (not just graph entries) in both directions
        return all(p.get_subscription_count() > 0 for p in self.pubs) and \
            self.sub.get_publisher_count() > 0

    def publish(self, index, stamp_ns, rgb):
        msg = self.Image(height=64, width=64, encoding='rgb8', step=192, data=rgb.tobytes())
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = topics.FRAME_CAMERA_FRONT if index == 0 else \
            topics.FRAME_CAMERA_FLOOR
        self.pubs[index].publish(msg)


def test_codes_for_every_pair_with_the_image_stamp_in_lock_step(spawn, ros_node):
    proc = _start(spawn)
    proc.wait_line('encoder ready', timeout=60)
    cam = _Camera(ros_node('camera_test'))
    assert spin_until(cam.node, cam.connected, 30), 'encoder node not discovered'
    reference = PairEncoder(load_checkpoint(DEFAULT_CHECKPOINT)[0])
    rng = np.random.default_rng(0)
    t0 = 5_000_000_000
    for i in range(12):
        stamp = t0 + i * 50_000_000
        front, floor = synthetic_pair(rng)
        if i == 5:
            cam.publish(0, stamp - 1, front)  # a front image whose floor never comes
        order = (1, 0) if i % 2 else (0, 1)  # either camera may come first
        for idx in order:
            cam.publish(idx, stamp, (front, floor)[idx])
        # lock-step: the next pair only after the codes of this one
        assert spin_until(cam.node, lambda: stamp in cam.codes, 15), \
            f'no codes for stamp {stamp}; got {sorted(cam.codes)}\n{proc.output[-2000:]}'
        msg = cam.codes[stamp]
        codes, losses = reference.encode(front, floor)
        assert (msg.code_height, msg.code_width) == (2, 2)
        np.testing.assert_allclose(np.array(msg.front), codes[0], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(np.array(msg.floor), codes[1], rtol=1e-4, atol=1e-5)
        assert msg.front_loss == pytest.approx(losses[0], rel=1e-4, abs=1e-6)
        assert 0.0 <= msg.floor_loss <= 1.0
        assert msg.header.frame_id == topics.FRAME_BASE
    assert sorted(cam.codes) == [t0 + i * 50_000_000 for i in range(12)]
    proc.signal(signal.SIGINT)
    assert proc.wait(15) == 0
    summary = [line for line in proc.lines if 'pairs encoded' in line]
    assert summary and summary[-1].endswith(
        '12 pairs encoded, 1 unpaired images dropped, 0 rejected'), summary


def test_online_training_keeps_codes_flowing_and_saves(spawn, ros_node, tmp_path):
    out = tmp_path / 'online.pt'
    proc = _start(spawn, 'online_training:=true', 'online_max_epochs:=3',
                  f'save_checkpoint:={out}')
    proc.wait_line('online training on', timeout=60)
    cam = _Camera(ros_node('camera_online'))
    assert spin_until(cam.node, cam.connected, 30), 'encoder node not discovered'
    rng = np.random.default_rng(1)
    stamps = [7_000_000_000 + i * 50_000_000 for i in range(8)]
    for stamp in stamps:
        front, floor = synthetic_pair(rng)
        cam.publish(0, stamp, front)
        cam.publish(1, stamp, floor)
        assert spin_until(cam.node, lambda: stamp in cam.codes, 15), proc.output[-2000:]
    proc.signal(signal.SIGINT)
    assert proc.wait(30) == 0, proc.output[-2000:]
    model, meta = load_checkpoint(out, code_size=2)
    online = meta['training']['online']
    assert online['images_seen'] == 16
    assert online['batches_trained'] + online['batches_dropped'] \
        + online['batches_abandoned'] == 4
    assert online['batches_trained'] >= 1


@pytest.mark.parametrize('param,message', [
    ('code_size:=4', 'does not match the requested 4x4'),
    ('checkpoint:=/nonexistent/enc.pt', '/nonexistent/enc.pt: file not found'),
    ('mode:=fast', "mode='fast'"),
])
def test_bad_start_parameters_fail_with_a_clear_message(spawn, param, message):
    proc = _start(spawn, param)
    rc = proc.wait(60)
    assert rc != 0 and message in proc.output, proc.output[-2000:]


@pytest.mark.skipif(not SIM_NODE.exists(), reason=f'sim node not built yet ({SIM_NODE})')
def test_sim_node_cameras_to_codes_in_lock_step(spawn, ros_node):
    """sim_node (cameras) -> encoder_node -> this test as the agent, 25 lock-step steps."""
    from uav_msgs.msg import ImageCodes, MotorCommand, RangeArray, VehicleStatus
    from uav_msgs.srv import ResetEpisode
    from geometry_msgs.msg import PointStamped, PoseStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Image, Imu

    from uav_common.convert import fill_command, fill_reset_request
    from uav_common.lockstep import required_topics, StepCollector
    from uav_common.qos import command_qos, sensor_qos

    sim = spawn([SIM_NODE, '--ros-args', '-r', f'__ns:=/{NS}', '-p', 'cameras:=true',
                 '-p', 'rangers:=false', '-p', 'scenario:=SC3', '-p', 'seed:=0'])
    enc = _start(spawn)
    sim.wait_line('sim ready', timeout=60)
    enc.wait_line('encoder ready', timeout=60)
    node = ros_node('lockstep_agent')
    collector = StepCollector(required_topics(images=True, codes=True))
    states, subs = [], []
    types = {topics.ODOM: Odometry, topics.POSE: PoseStamped, topics.IMU: Imu,
             topics.RANGE: RangeArray, topics.STATUS: VehicleStatus,
             topics.TARGET: PointStamped, topics.CAMERA_FRONT_IMAGE: Image,
             topics.CAMERA_FLOOR_IMAGE: Image, topics.ENCODER_CODES: ImageCodes}
    for name, msg_type in types.items():
        def _cb(msg, name=name):
            state = collector.add(name, msg)
            if state is not None:
                states.append(state)
        subs.append(node.create_subscription(msg_type, topics.resolve(NS, name), _cb,
                                             sensor_qos('lockstep')))
    cmd_pub = node.create_publisher(MotorCommand, topics.resolve(NS, topics.MOTOR_COMMAND),
                                    command_qos())
    client = node.create_client(ResetEpisode, topics.resolve(NS, topics.SRV_RESET))
    assert spin_until(node, lambda: client.service_is_ready()
                      and all(s.get_publisher_count() > 0 for s in subs)
                      and cmd_pub.get_subscription_count() > 0, 30), 'graph not discovered'
    # Discovery is pairwise: the test seeing both nodes does not prove that the sim has matched
    # the encoder's subscriptions, and images published before that are lost (volatile QoS).
    # So the first episode is retried until its first step is complete; from then on no step
    # may miss its codes.
    for attempt in range(4):
        collector.reset()
        states.clear()
        future = client.call_async(fill_reset_request(ResetEpisode.Request(), seed=3))
        assert spin_until(node, future.done, 30) and future.result().success
        if spin_until(node, lambda: len(states) > 0, 5):
            break
    else:
        pytest.fail(f'no complete first step in 4 resets; missing {collector.missing()}\n'
                    f'encoder:\n{enc.output[-1500:]}')
    reference = PairEncoder(load_checkpoint(DEFAULT_CHECKPOINT)[0])
    cmd = MotorCommand()
    hover = np.full(4, 50.0, dtype=np.float32)
    for i in range(25):
        assert spin_until(node, lambda: len(states) > i, 20), (
            f'step {i}: incomplete, missing {collector.missing()}\nsim:\n{sim.output[-1500:]}'
            f'\nencoder:\n{enc.output[-1500:]}')
        state = states[i]
        assert state.image_front.shape == (64, 64, 3) and state.code_front.shape == (4,)
        codes, _ = reference.encode(state.image_front, state.image_floor)
        np.testing.assert_allclose(state.code_front, codes[0], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(state.code_floor, codes[1], rtol=1e-4, atol=1e-5)
        cmd_pub.publish(fill_command(cmd, state.stamp_ns, hover))
    stamps = [s.stamp_ns for s in states[:25]]
    assert np.all(np.diff(stamps) == 50_000_000), stamps  # one control period each, none lost
    assert collector.dropped == 0
