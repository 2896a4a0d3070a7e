"""StepState <-> messages of the topic contract, exact both ways. No rclpy (messages only).

Sim side: :class:`StepMessages` holds one preallocated message per step topic and
:meth:`StepMessages.fill` writes a :class:`~uav_common.state.StepState` into them (every
``header.stamp`` = ``state.stamp_ns``). Agent side: :func:`state_from_messages` rebuilds the
StepState from the step's messages; ``state_from_messages(**msgs.as_kwargs())`` returns a state
equal to the one filled in (float32 fields were float32 already; see ``uav_common.state``).
``last_command`` is not on any sim topic: pass it (the agent knows what it sent).

Also: :func:`fill_command` / :func:`pwm_from_command` for ``motors/command``,
:func:`fill_reset_request` / :func:`start_from_request` for ``sim/reset``, stamp helpers, and
quaternion helpers (x, y, z, w; body -> world; roll-pitch-yaw = ROS/PyBullet convention
R = Rz(yaw) Ry(pitch) Rx(roll)).

Example (agent side)::

    msgs = {topics.ODOM: odom, topics.IMU: imu, ...}      # one stamp
    state = state_from_messages(odom=odom, imu=imu, range_array=rng, status=st, target=tg)
"""
import math

import numpy as np

from uav_common import topics
from uav_common.state import RANGE_COUNT, StepState

_NS = 1_000_000_000
RANGER_FRAMES = topics.RANGER_FRAMES
"""frame_id of each Range in RangeArray (its one home: :data:`uav_common.topics.RANGER_FRAMES`)."""


# ----------------------------------------------------------------------------- stamps

def stamp_to_ns(stamp):
    """builtin_interfaces/Time -> int nanoseconds."""
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def set_stamp(stamp, ns):
    """Write int nanoseconds ``ns`` (>= 0) into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(int(ns), _NS)


# ----------------------------------------------------------------------------- rotations

def quat_to_matrix(q):
    """Rotation matrix (3, 3) float64 (body -> world) of quaternion ``q`` = (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_to_quat(m):
    """Quaternion (x, y, z, w), (4,) float64, w >= 0, of rotation matrix ``m`` (3, 3)."""
    m = np.asarray(m, dtype=np.float64)
    t = m[0, 0] + m[1, 1] + m[2, 2]
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax([m[0, 0], m[1, 1], m[2, 2]]))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = s / 4
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return q if q[3] >= 0 else -q


def quat_to_rpy(q):
    """(roll, pitch, yaw) [rad] of quaternion (x, y, z, w), R = Rz(yaw) Ry(pitch) Rx(roll)."""
    x, y, z, w = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def rpy_to_quat(rpy):
    """Quaternion (x, y, z, w), (4,) float64, of roll-pitch-yaw [rad] (inverse of quat_to_rpy)."""
    cr, sr = math.cos(rpy[0] / 2), math.sin(rpy[0] / 2)
    cp, sp = math.cos(rpy[1] / 2), math.sin(rpy[1] / 2)
    cy, sy = math.cos(rpy[2] / 2), math.sin(rpy[2] / 2)
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


# ----------------------------------------------------------------------------- sim side

def _xyz(vec, arr):
    vec.x, vec.y, vec.z = float(arr[0]), float(arr[1]), float(arr[2])


def _quat(msg, q):
    msg.x, msg.y, msg.z, msg.w = float(q[0]), float(q[1]), float(q[2]), float(q[3])


class StepMessages:
    """Preallocated messages of one control step, mutated in place by :meth:`fill`.

    Attributes ``odom``, ``pose``, ``imu``, ``range``, ``status``, ``target`` always;
    ``image_front``, ``info_front``, ``image_floor``, ``info_floor`` when ``images`` (else None).
    """

    def __init__(self, range_fov, range_max, images=False, image_size=64, focal_px=None):
        """Build the messages; ``range_fov`` full cone angle [rad], ``range_max`` [m].

        ``image_size`` [px] and ``focal_px`` [px] (camera_info) apply when ``images``.
        """
        from geometry_msgs.msg import PointStamped, PoseStamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu, Range
        from uav_msgs.msg import RangeArray, VehicleStatus

        self.odom = Odometry()
        self.odom.header.frame_id = topics.FRAME_WORLD
        self.odom.child_frame_id = topics.FRAME_BASE
        self.pose = PoseStamped()
        self.pose.header.frame_id = topics.FRAME_WORLD
        self.imu = Imu()
        self.imu.header.frame_id = topics.FRAME_BASE
        self.range = RangeArray()
        self.range.header.frame_id = topics.FRAME_BASE
        items = []
        for frame in RANGER_FRAMES:
            item = Range()
            item.header.frame_id = frame
            item.radiation_type = Range.ULTRASOUND
            item.field_of_view = float(range_fov)
            item.min_range = 0.0
            item.max_range = float(range_max)
            item.range = math.inf
            items.append(item)
        self.range.ranges = items
        self._range_items = self.range.ranges
        self.status = VehicleStatus()
        self.status.header.frame_id = topics.FRAME_WORLD
        self.target = PointStamped()
        self.target.header.frame_id = topics.FRAME_WORLD
        self._headers = [self.odom.header, self.pose.header, self.imu.header, self.range.header,
                         self.status.header, self.target.header]
        self._headers += [r.header for r in self._range_items]
        self.image_front = self.info_front = self.image_floor = self.info_floor = None
        if images:
            from sensor_msgs.msg import CameraInfo, Image
            focal = float(focal_px if focal_px is not None else image_size / 2)
            c = (image_size - 1) / 2.0
            for cam, frame in (('front', topics.FRAME_CAMERA_FRONT),
                               ('floor', topics.FRAME_CAMERA_FLOOR)):
                img = Image()
                img.header.frame_id = frame
                img.height = img.width = int(image_size)
                img.encoding = 'rgb8'
                img.is_bigendian = 0
                img.step = 3 * int(image_size)
                info = CameraInfo()
                info.header.frame_id = frame
                info.height = info.width = int(image_size)
                info.distortion_model = 'plumb_bob'
                info.d = [0.0] * 5
                info.k = [focal, 0.0, c, 0.0, focal, c, 0.0, 0.0, 1.0]
                info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
                info.p = [focal, 0.0, c, 0.0, 0.0, focal, c, 0.0, 0.0, 0.0, 1.0, 0.0]
                setattr(self, 'image_' + cam, img)
                setattr(self, 'info_' + cam, info)
                self._headers += [img.header, info.header]
        self._last_front = self._last_floor = None

    def fill(self, state):
        """Write ``state`` into the messages (all stamps = ``state.stamp_ns``)."""
        sec, nsec = divmod(int(state.stamp_ns), _NS)
        for header in self._headers:
            header.stamp.sec = sec
            header.stamp.nanosec = nsec
        pose = self.odom.pose.pose
        _xyz(pose.position, state.position)
        _quat(pose.orientation, state.orientation)
        _xyz(self.odom.twist.twist.linear, state.linear_velocity)
        _xyz(self.odom.twist.twist.angular, state.angular_velocity)
        _xyz(self.pose.pose.position, state.position)
        _quat(self.pose.pose.orientation, state.orientation)
        _quat(self.imu.orientation, state.orientation)
        _xyz(self.imu.angular_velocity, state.angular_velocity)
        _xyz(self.imu.linear_acceleration, state.linear_acceleration)
        for item, value in zip(self._range_items, state.ranges.tolist()):
            item.range = value
        st = self.status
        st.episode_id = int(state.episode_id)
        st.step = int(state.step)
        st.collision = bool(state.collision)
        st.collision_with = state.collision_with
        st.inside_arena = bool(state.inside_arena)
        st.distance_to_target = float(state.distance_to_target)
        st.clipped_commands = int(state.clipped_commands)
        st.scenario = state.scenario
        _xyz(self.target.point, state.target)
        if self.image_front is not None and state.image_front is not None:
            # images are held between renders: only copy the bytes when the array changed
            if state.image_front is not self._last_front:
                self.image_front.data = state.image_front.tobytes()
                self._last_front = state.image_front
            if state.image_floor is not self._last_floor:
                self.image_floor.data = state.image_floor.tobytes()
                self._last_floor = state.image_floor

    def items(self):
        """(topic name, message) of every step topic in publish order (cameras if enabled)."""
        out = [(topics.ODOM, self.odom), (topics.POSE, self.pose), (topics.IMU, self.imu),
               (topics.RANGE, self.range), (topics.STATUS, self.status),
               (topics.TARGET, self.target)]
        if self.image_front is not None:
            out += [(topics.CAMERA_FRONT_IMAGE, self.image_front),
                    (topics.CAMERA_FRONT_INFO, self.info_front),
                    (topics.CAMERA_FLOOR_IMAGE, self.image_floor),
                    (topics.CAMERA_FLOOR_INFO, self.info_floor)]
        return out

    def as_kwargs(self):
        """Keyword arguments of :func:`state_from_messages` for these messages."""
        return dict(odom=self.odom, imu=self.imu, range_array=self.range, status=self.status,
                    target=self.target, image_front=self.image_front,
                    image_floor=self.image_floor)


# ----------------------------------------------------------------------------- agent side

def image_to_array(msg):
    """sensor_msgs/Image rgb8 -> (height, width, 3) uint8 array (a copy)."""
    if msg.encoding != 'rgb8':
        raise ValueError(f'image encoding {msg.encoding!r}: only rgb8 is supported')
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if data.size != msg.height * msg.width * 3:
        raise ValueError(f'image data has {data.size} bytes, expected '
                         f'{msg.height}x{msg.width}x3')
    return data.reshape(msg.height, msg.width, 3).copy()


def state_from_messages(odom, imu, range_array, status, target, image_front=None,
                        image_floor=None, codes=None, last_command=None, same_stamp=True,
                        default_target=None):
    """Rebuild the :class:`StepState` of one step from its messages (stamp from ``odom``).

    ``codes``: uav_msgs/ImageCodes or None. ``last_command``: PWM (4,) the agent applied
    (float32), default zeros. Raises ValueError if the messages' stamps differ, unless
    ``same_stamp`` is False (real time: each topic's newest message, whatever its stamp).
    Real time also allows what a hardware driver need not publish: ``range_array`` None (no
    rangers: every range +inf), ``status`` None (episode 1, step 0, no collision, inside the
    arena, distance from odom and target) and ``target`` None (then ``default_target``, (3,)
    [m, world], is the target).
    """
    stamp = stamp_to_ns(odom.header.stamp)
    if same_stamp:
        for name, msg in (('imu', imu), ('range', range_array), ('status', status),
                          ('target', target), ('image_front', image_front),
                          ('image_floor', image_floor), ('codes', codes)):
            if msg is not None and stamp_to_ns(msg.header.stamp) != stamp:
                raise ValueError(f'{name} stamp {stamp_to_ns(msg.header.stamp)} != odom stamp '
                                 f'{stamp}')
    p = odom.pose.pose.position
    q = odom.pose.pose.orientation
    v = odom.twist.twist.linear
    w = imu.angular_velocity
    a = imu.linear_acceleration
    if target is not None:
        goal = np.array([target.point.x, target.point.y, target.point.z])
    elif default_target is not None:
        goal = np.array(default_target, dtype=np.float64).reshape(3)
    else:
        raise ValueError('no target message and no default target')
    if range_array is None:
        ranges = np.full(RANGE_COUNT, np.inf, dtype=np.float32)
    elif len(range_array.ranges) != RANGE_COUNT:
        raise ValueError(f'RangeArray has {len(range_array.ranges)} ranges, expected '
                         f'{RANGE_COUNT}')
    else:
        ranges = np.array([r.range for r in range_array.ranges], dtype=np.float32)
    position = np.array([p.x, p.y, p.z])
    state = StepState(
        stamp_ns=stamp, position=position, orientation=np.array([q.x, q.y, q.z, q.w]),
        linear_velocity=np.array([v.x, v.y, v.z]), angular_velocity=np.array([w.x, w.y, w.z]),
        linear_acceleration=np.array([a.x, a.y, a.z]), ranges=ranges, target=goal,
        last_command=(np.zeros(4, dtype=np.float32) if last_command is None
                      else np.asarray(last_command, dtype=np.float32).copy()))
    if status is None:
        state.episode_id = 1
        state.distance_to_target = float(np.float32(np.linalg.norm(position - goal)))
        state.scenario = ''
    else:
        state.episode_id = int(status.episode_id)
        state.step = int(status.step)
        state.collision = bool(status.collision)
        state.collision_with = status.collision_with
        state.inside_arena = bool(status.inside_arena)
        state.distance_to_target = float(status.distance_to_target)
        state.scenario = status.scenario
        state.clipped_commands = int(status.clipped_commands)
    if image_front is not None:
        state.image_front = image_to_array(image_front)
    if image_floor is not None:
        state.image_floor = image_to_array(image_floor)
    if codes is not None:
        state.code_front = np.asarray(codes.front, dtype=np.float32).copy()
        state.code_floor = np.asarray(codes.floor, dtype=np.float32).copy()
        state.code_loss = float(np.float32((codes.front_loss + codes.floor_loss) / 2))
    return state


# ----------------------------------------------------------------------------- commands, reset

def fill_command(msg, stamp_ns, pwm):
    """Write PWM (4,) [%] and the answered observation's stamp into a MotorCommand in place."""
    set_stamp(msg.header.stamp, stamp_ns)
    msg.header.frame_id = topics.FRAME_BASE
    msg.pwm = np.asarray(pwm, dtype=np.float32)
    return msg


def pwm_from_command(msg):
    """Return (stamp_ns, PWM (4,) float64 copy) of a MotorCommand."""
    return stamp_to_ns(msg.header.stamp), np.array(msg.pwm, dtype=np.float64)


def fill_reset_request(req, seed=None, scenario='', start=None, target=None):
    """Fill a ResetEpisode.Request in place.

    ``seed``: int or None (continue the stream); ``scenario``: '' keeps the current one;
    ``start``: object with ``position`` (3,) [m, world], ``rpy`` (3,) [rad],
    ``linear_velocity`` (3,) [m/s, world], ``angular_velocity`` (3,) [rad/s, body] (e.g.
    ``uav_sim.world.StartState``) or None to sample; ``target`` (3,) [m, world] or None.
    """
    req.use_seed = seed is not None
    req.seed = int(seed) if seed is not None else 0
    req.scenario = scenario or ''
    req.use_start_state = start is not None
    if start is not None:
        q = rpy_to_quat(np.asarray(start.rpy, dtype=np.float64))
        _xyz(req.start_pose.position, np.asarray(start.position, dtype=np.float64))
        _quat(req.start_pose.orientation, q)
        v_body = quat_to_matrix(q).T @ np.asarray(start.linear_velocity, dtype=np.float64)
        _xyz(req.start_twist.linear, v_body)
        _xyz(req.start_twist.angular, np.asarray(start.angular_velocity, dtype=np.float64))
    req.use_target = target is not None
    if target is not None:
        _xyz(req.target, np.asarray(target, dtype=np.float64))
    return req


def start_from_request(req):
    """Return the start state of a ResetEpisode.Request, or None if ``use_start_state`` is false.

    A dict(position, rpy, linear_velocity [world], angular_velocity [body]) of (3,) float64.

    The request's twist is in base_link; it is rotated into world for ``linear_velocity``.
    Raises ValueError on a non-finite value or a zero quaternion.
    """
    if not req.use_start_state:
        return None
    p, q = req.start_pose.position, req.start_pose.orientation
    quat = np.array([q.x, q.y, q.z, q.w])
    norm = float(np.linalg.norm(quat))
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f'start_pose.orientation {quat.tolist()} is not a valid quaternion')
    quat /= norm
    position = np.array([p.x, p.y, p.z])
    lin = np.array([req.start_twist.linear.x, req.start_twist.linear.y,
                    req.start_twist.linear.z])
    ang = np.array([req.start_twist.angular.x, req.start_twist.angular.y,
                    req.start_twist.angular.z])
    for name, arr in (('start_pose.position', position), ('start_twist.linear', lin),
                      ('start_twist.angular', ang)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f'{name} {arr.tolist()} is not finite')
    return dict(position=position, rpy=quat_to_rpy(quat),
                linear_velocity=quat_to_matrix(quat) @ lin, angular_velocity=ang)
