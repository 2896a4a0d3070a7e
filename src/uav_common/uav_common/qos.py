"""QoS profiles of the uav_rl contract: the one place they are defined.

Lock-step mode (training, evaluation) is reliable with bounded queues so that nothing is lost;
real-time mode (playback, hardware-like) uses best-effort sensor data. Imports rclpy.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LOCKSTEP = 'lockstep'
REALTIME = 'realtime'
MODES = (LOCKSTEP, REALTIME)

#: depth of lock-step queues, bounded. A reliable KEEP_LAST writer overwrites what a slow
#: reader has not acknowledged once ``depth`` samples are outstanding: with 10 the recorder lost
#: 14 consecutive steps of every topic in a 36 s soak at 300-400 steps/s (scripts/soak.py); 500
#: is 1.2-1.7 s of slack at that rate (a few MB of history for the camera topics)
LOCKSTEP_DEPTH = 500


def _keep_last(depth, reliable=True, transient_local=False) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                      else DurabilityPolicy.VOLATILE)


def sensor_qos(mode: str) -> QoSProfile:
    """Sensor topics (odom, pose, imu, range, cameras, status, target, codes)."""
    if mode == LOCKSTEP:
        return _keep_last(LOCKSTEP_DEPTH)
    if mode == REALTIME:
        return _keep_last(1, reliable=False)
    raise ValueError(f'unknown stepping mode {mode!r}; expected one of {MODES}')


def command_qos() -> QoSProfile:
    """``motors/command``: reliable in both modes (a command is never silently dropped)."""
    return _keep_last(LOCKSTEP_DEPTH)


def clock_qos() -> QoSProfile:
    """``/clock``: reliable publisher, compatible with rclpy's best-effort time source."""
    return _keep_last(1)


def report_qos() -> QoSProfile:
    """``agent/episode``: reliable, the last 100 kept for late joiners."""
    return _keep_last(100, transient_local=True)


def tf_qos() -> QoSProfile:
    """``/tf``: tf2_ros's dynamic broadcaster profile (reliable, volatile, last 100)."""
    return _keep_last(100)


def tf_static_qos() -> QoSProfile:
    """``/tf_static``: tf2_ros's static broadcaster profile (reliable, transient local, 1)."""
    return _keep_last(1, transient_local=True)


def markers_qos() -> QoSProfile:
    """``scene/markers``, ``scene/people``: reliable, transient local, the last array."""
    return _keep_last(1, transient_local=True)
