"""uav_common.convert (StepState <-> messages) and uav_common.lockstep (collect by stamp)."""
import copy

import numpy as np
import pytest

from uav_common import topics
from uav_common.convert import (fill_command, fill_reset_request, pwm_from_command,
                                quat_to_matrix, quat_to_rpy, rpy_to_quat, start_from_request,
                                state_from_messages, StepMessages)
from uav_common.lockstep import required_topics, StepCollector, StepTimeout
from uav_sim.world import StartState, World, WorldConfig


def _assert_states_equal(a, b):
    for key, value in a.__dict__.items():
        other = getattr(b, key)
        if isinstance(value, np.ndarray):
            assert other is not None and value.dtype == other.dtype, key
            assert np.array_equal(value, other), key
        else:
            assert value == other, (key, value, other)


@pytest.fixture(scope='module')
def states():
    w = World(WorldConfig(scenario='SC3', cameras=True), seed=4)
    out = [w.reset(start=StartState(position=[0.0, 0.0, 0.6], rpy=[0.2, -0.1, 1.0]))]
    for pwm in ([200.0, 0.0, 9.0, 9.0], [0.0] * 4, [0.0] * 4):
        out.append(w.step(np.array(pwm)))
    w.close()
    return out


def test_round_trip_is_exact(states):
    msgs = StepMessages(range_fov=0.5236, range_max=3.0, images=True, focal_px=55.4)
    for state in states:
        msgs.fill(state)
        back = state_from_messages(last_command=state.last_command, **msgs.as_kwargs())
        _assert_states_equal(state, back)
    assert np.isinf(back.ranges).any() and back.clipped_commands == 1
    for _, msg in msgs.items():
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == states[-1].stamp_ns
    assert msgs.range.ranges[3].header.stamp == msgs.odom.header.stamp
    assert msgs.range.ranges[0].header.frame_id == 'range_top'


def test_state_from_messages_rejects_mixed_stamps(states):
    msgs = StepMessages(range_fov=0.5, range_max=3.0)
    msgs.fill(states[1])
    imu = copy.deepcopy(msgs.imu)
    msgs.fill(states[2])
    with pytest.raises(ValueError, match='imu stamp'):
        state_from_messages(odom=msgs.odom, imu=imu, range_array=msgs.range,
                            status=msgs.status, target=msgs.target)


def test_command_and_reset_helpers():
    from uav_msgs.msg import MotorCommand
    from uav_msgs.srv import ResetEpisode
    msg = fill_command(MotorCommand(), 123_000_000_456, [1.0, 2.0, 3.0, 100.0])
    stamp, pwm = pwm_from_command(msg)
    assert stamp == 123_000_000_456 and pwm.tolist() == [1.0, 2.0, 3.0, 100.0]
    start = StartState(position=[1.0, 2.0, 3.0], rpy=[0.3, -0.2, 2.5],
                       linear_velocity=[0.5, -1.0, 0.2], angular_velocity=[0.1, 0.2, 0.3])
    req = fill_reset_request(ResetEpisode.Request(), seed=0, scenario='SC2', start=start,
                             target=[4.0, 5.0, 1.3])
    assert req.use_seed and req.seed == 0 and req.use_target and req.scenario == 'SC2'
    back = start_from_request(req)
    for key in ('position', 'rpy', 'linear_velocity', 'angular_velocity'):
        np.testing.assert_allclose(back[key], getattr(start, key), atol=1e-12)
    req.start_pose.orientation.w = float('nan')
    with pytest.raises(ValueError, match='quaternion'):
        start_from_request(req)
    assert start_from_request(ResetEpisode.Request()) is None


def test_quaternion_helpers_match_pybullet():
    import pybullet as pb
    rpy = [0.4, -0.3, 2.0]
    q = rpy_to_quat(rpy)
    np.testing.assert_allclose(q, pb.getQuaternionFromEuler(rpy), atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(q).ravel(), pb.getMatrixFromQuaternion(q),
                               atol=1e-12)
    np.testing.assert_allclose(quat_to_rpy(q), rpy, atol=1e-12)


def _copies(msgs):
    return {name: copy.deepcopy(m) for name, m in msgs.items()}


def test_collector_groups_by_stamp_and_names_missing(states):
    req = required_topics(images=True)
    assert topics.CAMERA_FRONT_IMAGE in req and topics.ODOM in req
    collector = StepCollector(req)
    msgs = StepMessages(range_fov=0.5, range_max=3.0, images=True)
    msgs.fill(states[1])
    first = _copies(msgs)
    msgs.fill(states[2])
    second = _copies(msgs)
    # interleave: all of step 2 but imu, then step 1 minus the floor image
    for name in req:
        if name != topics.IMU:
            assert collector.add(name, second[name], now=1.0) is None
    for name in req:
        if name != topics.CAMERA_FLOOR_IMAGE:
            assert collector.add(name, first[name], now=1.5) is None
    assert collector.pending() == [states[1].stamp_ns, states[2].stamp_ns]
    assert collector.missing() == (topics.CAMERA_FLOOR_IMAGE,)
    assert collector.missing(states[2].stamp_ns) == (topics.IMU,)
    with pytest.raises(StepTimeout, match='camera/floor/image_raw') as err:
        collector.check(now=3.0, timeout=1.0)
    assert err.value.stamp_ns == states[1].stamp_ns
    collector.check(now=2.0, timeout=1.0)           # within the timeout: no error
    state = collector.add(topics.IMU, second[topics.IMU], now=2.0, last_command=[1, 2, 3, 4])
    assert state is not None and state.stamp_ns == states[2].stamp_ns
    _assert_states_equal(state, state_from_messages(
        last_command=[1, 2, 3, 4], **{k: v for k, v in msgs.as_kwargs().items()}))
    assert collector.dropped == 1 and collector.pending() == []   # step 1 superseded
    # late messages of an older step are ignored
    assert collector.add(topics.CAMERA_FLOOR_IMAGE, first[topics.CAMERA_FLOOR_IMAGE]) is None
    with pytest.raises(StepTimeout, match='no step message'):
        collector.check(now=10.0, timeout=1.0)


def test_collector_rejects_bad_topic_lists():
    with pytest.raises(ValueError, match='unknown topics'):
        StepCollector(required_topics() + ('odometry',))
    with pytest.raises(ValueError, match='must include'):
        StepCollector((topics.ODOM,))
