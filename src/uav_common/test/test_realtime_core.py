"""The real-time observation rule (uav_common.realtime), pure Python: what "complete" means when
topics arrive at different rates, stale topics, optional status and target."""
import subprocess
import sys

import numpy as np
import pytest

from uav_common import topics
from uav_common.convert import set_stamp
from uav_common.realtime import LatencyStats, LatestObservation, realtime_topics


def _msgs():
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu
    from uav_msgs.msg import RangeArray, VehicleStatus
    from sensor_msgs.msg import Range
    rng = RangeArray()
    rng.ranges = [Range(range=float(i) / 10) for i in range(10)]
    return Odometry(), Imu(), rng, VehicleStatus(), PointStamped()


def _stamped(msg, ns):
    set_stamp(msg.header.stamp, ns)
    return msg


def test_core_does_not_import_rclpy():
    code = ("import sys, uav_common.realtime; assert 'rclpy' not in sys.modules")
    subprocess.run([sys.executable, '-c', code], check=True)


def test_an_odom_waits_for_same_time_data_then_takes_the_newest_of_every_topic():
    odom, imu, _, _, _ = _msgs()
    latest = LatestObservation(realtime_topics(), 0.25, (0.0, 0.0, 1.7), sync_wait_s=0.005)
    # a sim: odom first, imu with the same stamp right after; the step is answered at the imu,
    # with the imu of that stamp (not the one of the step before)
    imu.angular_velocity.x = 0.1
    latest.add(topics.IMU, _stamped(imu, 900), now=0.00)
    odom.pose.pose.position.x = 1.0
    assert latest.add(topics.ODOM, _stamped(odom, 1000), now=0.01) is None
    assert latest.poll(0.012) is None                            # within the sync wait
    imu.angular_velocity.x = 0.5
    state = latest.add(topics.IMU, _stamped(imu, 1000), now=0.013, last_command=[50] * 4)
    assert state is not None and state.stamp_ns == 1000       # the command answers odom's stamp
    assert state.angular_velocity[0] == 0.5 and state.position[0] == 1.0
    np.testing.assert_array_equal(state.last_command, np.full(4, 50, np.float32))
    # no status, no target, no range: episode 1, the default target, nothing in range
    assert state.episode_id == 1 and not state.collision and state.inside_arena
    np.testing.assert_array_equal(state.target, [0.0, 0.0, 1.7])
    assert np.all(np.isinf(state.ranges))
    assert state.distance_to_target == pytest.approx(np.hypot(1.0, 1.7), rel=1e-6)
    # a slower imu (stamped before the odometry): answered after the sync wait, newest imu
    assert latest.add(topics.ODOM, _stamped(odom, 2000), now=0.05) is None
    assert latest.poll(0.052) is None
    state = latest.poll(0.056)
    assert state is not None and state.stamp_ns == 2000 and latest.waited == 1
    # a repeated or older odom is not a new step
    assert latest.add(topics.ODOM, _stamped(odom, 2000), now=0.06) is None
    assert latest.add(topics.ODOM, _stamped(odom, 900), now=0.06) is None
    assert latest.poll(0.1) is None
    assert latest.old == 2 and latest.answered == 2


def test_a_zero_sync_wait_answers_each_odom_at_once_with_the_newest_of_every_topic():
    """With ``sync_wait_s`` 0 an odometry is answered as it comes, without a poll.

    The rule before the sync wait: with the imu it finds even if that is stamped earlier; a
    stale one is given up at once.
    """
    odom, imu, *_ = _msgs()
    latest = LatestObservation(realtime_topics(), 0.25, (0.0, 0.0, 1.7), sync_wait_s=0.0)
    imu.angular_velocity.x = 0.1
    latest.add(topics.IMU, _stamped(imu, 900), now=0.00)
    state = latest.add(topics.ODOM, _stamped(odom, 1000), now=0.01)
    assert state is not None and state.stamp_ns == 1000 and state.angular_velocity[0] == 0.1
    assert not latest.waiting and latest.waited == 1 and latest.answered == 1
    # same-time data already there: answered, not counted as answered without it
    latest.add(topics.IMU, _stamped(imu, 2000), now=0.05)
    assert latest.add(topics.ODOM, _stamped(odom, 2000), now=0.05) is not None
    assert latest.waited == 1 and latest.answered == 2
    # the imu stops: the next odometry is given up when it comes, none left waiting
    assert latest.add(topics.ODOM, _stamped(odom, 3000), now=0.4) is None
    assert not latest.waiting and latest.incomplete == 1


def test_a_stale_required_topic_leaves_the_odom_unanswered_and_is_named():
    odom, imu, *_ = _msgs()
    latest = LatestObservation(realtime_topics(), 0.25, (0.0, 0.0, 1.7))
    assert latest.stale(0.0) == (topics.ODOM, topics.IMU)        # nothing yet
    latest.add(topics.IMU, _stamped(imu, 2), now=0.0)
    assert latest.add(topics.ODOM, _stamped(odom, 2), now=0.1) is not None
    # imu stops: 0.3 s later odom alone is not a complete observation, not even after the wait
    assert latest.add(topics.ODOM, _stamped(odom, 3), now=0.3) is None
    assert latest.poll(0.31) is None
    assert latest.stale(0.31) == (topics.IMU,) and latest.incomplete == 1
    latest.add(topics.IMU, _stamped(imu, 5), now=0.31)
    assert latest.add(topics.ODOM, _stamped(odom, 5), now=0.32) is not None
    assert latest.stale(0.32) == ()
    # an odometry superseded before its data came is counted too
    latest.add(topics.ODOM, _stamped(odom, 6), now=0.33)
    latest.add(topics.ODOM, _stamped(odom, 7), now=0.34)
    assert latest.incomplete == 2


def test_status_and_target_are_used_when_published_and_rangers_when_required():
    odom, imu, rng, status, target = _msgs()
    latest = LatestObservation(realtime_topics(rangers=True), 0.25, (0.0, 0.0, 1.7))
    assert topics.RANGE in latest.required
    status.episode_id, status.collision, status.inside_arena = 7, True, False
    target.point.x, target.point.y, target.point.z = 3.0, 2.0, 1.0
    for topic, msg in ((topics.IMU, imu), (topics.STATUS, status), (topics.TARGET, target)):
        latest.add(topic, _stamped(msg, 7), now=0.0)
    assert latest.add(topics.ODOM, _stamped(odom, 6), now=0.0) is None     # range required
    assert latest.poll(0.01) is None
    latest.add(topics.RANGE, _stamped(rng, 7), now=0.0)
    state = latest.add(topics.ODOM, _stamped(odom, 7), now=0.0)
    assert state.episode_id == 7 and state.collision and not state.inside_arena
    np.testing.assert_array_equal(state.target, [3.0, 2.0, 1.0])
    np.testing.assert_allclose(state.ranges, np.arange(10) / 10, rtol=1e-6)
    # a target holds until replaced (a mission source publishes it once); a stale status
    # falls back to "no status"
    latest.add(topics.IMU, _stamped(imu, 9), now=1.0)
    latest.add(topics.RANGE, _stamped(rng, 9), now=1.0)
    state = latest.add(topics.ODOM, _stamped(odom, 9), now=1.0)
    np.testing.assert_array_equal(state.target, [3.0, 2.0, 1.0])
    assert state.episode_id == 1 and not state.collision


def test_bad_settings_are_refused_naming_them():
    with pytest.raises(ValueError, match='must include'):
        LatestObservation((topics.ODOM,), 0.25, (0, 0, 1))
    with pytest.raises(ValueError, match='unknown topics'):
        LatestObservation(realtime_topics() + ('camera/front/image_raw',), 0.25, (0, 0, 1))
    with pytest.raises(ValueError, match='stale_after_s'):
        LatestObservation(realtime_topics(), 0.0, (0, 0, 1))
    with pytest.raises(ValueError, match='default_target'):
        LatestObservation(realtime_topics(), 0.1, (0, 0))
    with pytest.raises(ValueError, match='sync_wait_s'):
        LatestObservation(realtime_topics(), 0.1, (0, 0, 1), sync_wait_s=0.2)


def test_latency_stats():
    stats = LatencyStats(window=100)
    assert stats.summary() is None and 'no commands' in stats.describe('lat')
    for ms in range(1, 101):
        stats.add(ms / 1000)
    p50, p95, worst = stats.summary()
    assert p50 == pytest.approx(0.0505) and p95 == pytest.approx(0.09505) and worst == 0.1
    assert 'p95 95.05 ms' in stats.describe('lat')
