"""The step messages as serialized bytes (CDR), both ways, for the lock-step hot path. No rclpy.

rmw_fastrtps puts plain CDR on the wire (XCDR1, little endian: a 4-byte encapsulation header
``00 01 00 00``, then every primitive aligned to its size, at most 8, counted from the end of that
header). rclpy publishes such bytes as they are (``Publisher.publish(b'...')`` ->
``publish_raw``) and hands them out as they are (``create_subscription(..., raw=True)``), which
skips the Python <-> C message conversion that costs most of a lock-step hop (a Range array
deserialised into Python builds 10 Range, 11 Header and 11 Time objects). The bytes are the same
messages of the topic contract (README, "Topic contract"): any subscriber or publisher, raw or
not, interoperates (tests/test_sim_convert.py round-trips them through ``rclpy.serialization``).

Sim side: :class:`WireStepMessages` (same arguments as :class:`uav_common.convert.StepMessages`)
keeps one template per step topic with the constant fields (frame ids, range cone, camera
intrinsics) written once; :meth:`WireStepMessages.fill` packs the per-step values in place and
returns one ``bytes`` per topic. :func:`clock_bytes`, :func:`command_bytes` for ``/clock`` and
``motors/command``; :func:`command_from_wire` parses a command (the sim takes it raw).

Agent side: :func:`stamp_of` reads ``header.stamp`` [ns] of any stamped message (it is the first
field); :func:`state_from_wire` rebuilds the :class:`~uav_common.state.StepState` from the step's
bytes, equal to :func:`uav_common.convert.state_from_messages` of the same messages.
"""
import math
import struct

import numpy as np

from uav_common import topics
from uav_common.state import RANGE_COUNT, StepState

_NS = 1_000_000_000
_HEAD = b'\x00\x01\x00\x00'          # encapsulation CDR_LE, options 0
_SIZE = {'b': 1, 'B': 1, '?': 1, 'h': 2, 'H': 2, 'i': 4, 'I': 4, 'f': 4, 'q': 8, 'Q': 8,
         'd': 8}
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_F32 = struct.Struct('<f')
_3D = struct.Struct('<3d')
_4D = struct.Struct('<4d')
_7D = struct.Struct('<7d')
_IMU = struct.Struct('<4d9d3d9d3d9d')       # orientation, cov, angular velocity, cov, accel, cov
_TWIST = struct.Struct('<6d')
_STATUS_A = struct.Struct('<II?')           # episode_id, step, collision
_STATUS_B = struct.Struct('<fI')            # distance_to_target, clipped_commands
_RANGE_F = struct.Struct('<5f')             # field_of_view, min, max, range, variance
_IMAGE_A = struct.Struct('<II')             # height, width


class CdrError(ValueError):
    """Bytes that are not a little-endian plain-CDR message of the expected type."""


def _pad(pos, size):
    """``pos`` rounded up to a multiple of ``size``, counted from the end of the header."""
    return pos + (-(pos - 4) % size)


class CdrWriter:
    """Append-only CDR builder; each ``put`` returns the offset it wrote at (for templates)."""

    def __init__(self):
        """Start a message: the encapsulation header only."""
        self.buf = bytearray(_HEAD)

    def put(self, fmt, *values):
        """Append ``values`` packed as ``fmt`` (one type: '3d', '?', 'I'); return the offset."""
        size = _SIZE[fmt[-1]]
        self.buf.extend(bytes(_pad(len(self.buf), size) - len(self.buf)))
        offset = len(self.buf)
        self.buf.extend(struct.pack('<' + fmt, *values))
        return offset

    def string(self, text):
        """Append ``text`` in CDR: u32 length incl. NUL, UTF-8 bytes, NUL."""
        data = text.encode('utf-8') + b'\x00'
        self.put('I', len(data))
        self.buf.extend(data)

    def header(self, frame_id, stamp_ns=0):
        """Append a std_msgs/Header; return the offset of its stamp (sec i32, nanosec u32)."""
        sec, nsec = divmod(int(stamp_ns), _NS)
        offset = self.put('i', sec)
        self.put('I', nsec)
        self.string(frame_id)
        return offset

    def octets(self, data):
        """Append a sequence<uint8> (u32 length, bytes)."""
        self.put('I', len(data))
        self.buf.extend(data)


def clock_bytes(stamp_ns):
    """rosgraph_msgs/Clock of ``stamp_ns`` [ns] as CDR bytes."""
    return _HEAD + _STAMP.pack(*divmod(int(stamp_ns), _NS))


def command_bytes(stamp_ns, pwm, frame_id=topics.FRAME_BASE):
    """uav_msgs/MotorCommand (stamp [ns], PWM (4,) [%] as float32) as CDR bytes."""
    w = CdrWriter()
    w.header(frame_id, stamp_ns)
    w.put('4f', *(float(v) for v in pwm))
    return bytes(w.buf)


class WireStepMessages:
    """Preallocated CDR templates of one control step (see the module docstring).

    ``topics()`` lists (topic, message class) in publish order; ``fill(state)`` returns the
    bytes of each, in that order, every ``header.stamp`` = ``state.stamp_ns``.
    """

    def __init__(self, range_fov, range_max, images=False, image_size=64, focal_px=None):
        """Build the templates; arguments as :class:`uav_common.convert.StepMessages`."""
        self.images = bool(images)
        self.image_size = int(image_size)
        self._stamps = {}                     # topic -> offsets of its header stamps
        self._buf = {}                        # topic -> bytearray template
        w = CdrWriter()
        self._stamps[topics.ODOM] = [w.header(topics.FRAME_WORLD)]
        w.string(topics.FRAME_BASE)
        self._odom_pose = w.put('7d', 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
        w.put('36d', *([0.0] * 36))
        self._odom_twist = w.put('6d', *([0.0] * 6))
        w.put('36d', *([0.0] * 36))
        self._buf[topics.ODOM] = w.buf
        w = CdrWriter()
        self._stamps[topics.POSE] = [w.header(topics.FRAME_WORLD)]
        self._pose_pose = w.put('7d', 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
        self._buf[topics.POSE] = w.buf
        w = CdrWriter()
        self._stamps[topics.IMU] = [w.header(topics.FRAME_BASE)]
        self._imu_q = w.put('4d', 0.0, 0.0, 0.0, 1.0)
        w.put('9d', *([0.0] * 9))
        self._imu_w = w.put('3d', 0.0, 0.0, 0.0)
        w.put('9d', *([0.0] * 9))
        self._imu_a = w.put('3d', 0.0, 0.0, 0.0)
        w.put('9d', *([0.0] * 9))
        self._buf[topics.IMU] = w.buf
        w = CdrWriter()
        stamps = [w.header(topics.FRAME_BASE)]
        self._range_at = []
        for frame in topics.RANGER_FRAMES:
            stamps.append(w.header(frame))
            w.put('B', 0)                     # sensor_msgs/Range.ULTRASOUND
            w.put('f', float(range_fov))
            w.put('f', 0.0)
            w.put('f', float(range_max))
            self._range_at.append(w.put('f', math.inf))
            w.put('f', 0.0)                   # variance (0 = unknown, as Range() leaves it)
        self._stamps[topics.RANGE] = stamps
        self._buf[topics.RANGE] = w.buf
        self._status_key = None
        w = CdrWriter()
        self._stamps[topics.TARGET] = [w.header(topics.FRAME_WORLD)]
        self._target_at = w.put('3d', 0.0, 0.0, 0.0)
        self._buf[topics.TARGET] = w.buf
        self._order = [topics.ODOM, topics.POSE, topics.IMU, topics.RANGE, topics.STATUS,
                       topics.TARGET]
        if self.images:
            focal = float(focal_px if focal_px is not None else image_size / 2)
            c = (image_size - 1) / 2.0
            for info_topic, frame in ((topics.CAMERA_FRONT_INFO, topics.FRAME_CAMERA_FRONT),
                                      (topics.CAMERA_FLOOR_INFO, topics.FRAME_CAMERA_FLOOR)):
                w = CdrWriter()
                self._stamps[info_topic] = [w.header(frame)]
                w.put('I', int(image_size))
                w.put('I', int(image_size))
                w.string('plumb_bob')
                w.put('I', 5)
                w.put('5d', *([0.0] * 5))
                w.put('9d', focal, 0.0, c, 0.0, focal, c, 0.0, 0.0, 1.0)
                w.put('9d', 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
                w.put('12d', focal, 0.0, c, 0.0, 0.0, focal, c, 0.0, 0.0, 0.0, 1.0, 0.0)
                w.put('2I', 0, 0)             # binning
                w.put('4I', 0, 0, 0, 0)       # roi
                w.put('?', False)
                self._buf[info_topic] = w.buf
            self._order += [topics.CAMERA_FRONT_IMAGE, topics.CAMERA_FRONT_INFO,
                            topics.CAMERA_FLOOR_IMAGE, topics.CAMERA_FLOOR_INFO]
            self._image_frames = {topics.CAMERA_FRONT_IMAGE: topics.FRAME_CAMERA_FRONT,
                                  topics.CAMERA_FLOOR_IMAGE: topics.FRAME_CAMERA_FLOOR}
            self._image_src = {topics.CAMERA_FRONT_IMAGE: None, topics.CAMERA_FLOOR_IMAGE: None}
        self._out = [b''] * len(self._order)

    def topics(self):
        """(topic, message class) of every step topic in publish order (cameras if enabled)."""
        from geometry_msgs.msg import PointStamped, PoseStamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import CameraInfo, Image, Imu
        from uav_msgs.msg import RangeArray, VehicleStatus
        types = {topics.ODOM: Odometry, topics.POSE: PoseStamped, topics.IMU: Imu,
                 topics.RANGE: RangeArray, topics.STATUS: VehicleStatus,
                 topics.TARGET: PointStamped, topics.CAMERA_FRONT_IMAGE: Image,
                 topics.CAMERA_FLOOR_IMAGE: Image, topics.CAMERA_FRONT_INFO: CameraInfo,
                 topics.CAMERA_FLOOR_INFO: CameraInfo}
        return [(t, types[t]) for t in self._order]

    def _status(self, state):
        key = (state.collision_with, state.scenario)
        if key != self._status_key:           # strings move the later fields: re-layout
            w = CdrWriter()
            self._stamps[topics.STATUS] = [w.header(topics.FRAME_WORLD)]
            self._status_a = w.put('I', 0)
            w.put('I', 0)
            w.put('?', False)
            w.string(state.collision_with)
            self._status_inside = w.put('?', True)
            self._status_b = w.put('f', 0.0)
            w.put('I', 0)
            w.string(state.scenario)
            self._buf[topics.STATUS] = w.buf
            self._status_key = key
        buf = self._buf[topics.STATUS]
        _STATUS_A.pack_into(buf, self._status_a, int(state.episode_id), int(state.step),
                            bool(state.collision))
        buf[self._status_inside] = 1 if state.inside_arena else 0
        _STATUS_B.pack_into(buf, self._status_b, float(state.distance_to_target),
                            int(state.clipped_commands))

    def _image(self, topic, array, stamp_ns):
        if array is self._image_src[topic]:
            return
        w = CdrWriter()
        self._stamps[topic] = [w.header(self._image_frames[topic], stamp_ns)]
        height, width = array.shape[:2]
        w.put('I', int(height))
        w.put('I', int(width))
        w.string('rgb8')
        w.put('B', 0)
        w.put('I', 3 * int(width))
        w.octets(np.ascontiguousarray(array, dtype=np.uint8).tobytes())
        self._buf[topic] = w.buf
        self._image_src[topic] = array

    def fill(self, state):
        """Write ``state`` into the templates; return the list of bytes in publish order."""
        self._status(state)
        if self.images and state.image_front is not None:
            self._image(topics.CAMERA_FRONT_IMAGE, state.image_front, state.stamp_ns)
            self._image(topics.CAMERA_FLOOR_IMAGE, state.image_floor, state.stamp_ns)
        sec, nsec = divmod(int(state.stamp_ns), _NS)
        pack_stamp = _STAMP.pack_into
        for topic, offsets in self._stamps.items():
            buf = self._buf[topic]
            for offset in offsets:
                pack_stamp(buf, offset, sec, nsec)
        p = state.position.tolist()
        q = state.orientation.tolist()
        w = state.angular_velocity.tolist()
        buf = self._buf[topics.ODOM]
        _7D.pack_into(buf, self._odom_pose, *p, *q)
        _TWIST.pack_into(buf, self._odom_twist, *state.linear_velocity.tolist(), *w)
        _7D.pack_into(self._buf[topics.POSE], self._pose_pose, *p, *q)
        buf = self._buf[topics.IMU]
        _4D.pack_into(buf, self._imu_q, *q)
        _3D.pack_into(buf, self._imu_w, *w)
        _3D.pack_into(buf, self._imu_a, *state.linear_acceleration.tolist())
        buf = self._buf[topics.RANGE]
        pack_f = _F32.pack_into
        for offset, value in zip(self._range_at, state.ranges.tolist()):
            pack_f(buf, offset, value)
        _3D.pack_into(self._buf[topics.TARGET], self._target_at, *state.target.tolist())
        out = self._out
        for k, topic in enumerate(self._order):
            out[k] = bytes(self._buf[topic])
        return out


class TfWire:
    """``/tf`` of a step as CDR bytes: tf2_msgs/TFMessage holding world -> base_link.

    A template like :class:`WireStepMessages` (the sim publishes it every step); ``fill``
    writes the stamp and the pose (position [m, world], quaternion xyzw) and returns bytes.
    """

    def __init__(self):
        """Build the template (one TransformStamped)."""
        w = CdrWriter()
        w.put('I', 1)                              # sequence<TransformStamped> of one
        self._stamp = w.header(topics.FRAME_WORLD)
        w.string(topics.FRAME_BASE)                # child_frame_id
        self._pose = w.put('7d', 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
        self._buf = w.buf

    def fill(self, stamp_ns, position, orientation):
        """Bytes of the transform at ``stamp_ns`` [ns] to ``position``, ``orientation``."""
        _STAMP.pack_into(self._buf, self._stamp, *divmod(int(stamp_ns), _NS))
        _7D.pack_into(self._buf, self._pose, *position.tolist(), *orientation.tolist())
        return bytes(self._buf)


# ----------------------------------------------------------------------------- agent side

def _check(data):
    if len(data) < 12 or data[1] != 1:
        raise CdrError(f'not a little-endian CDR message ({len(data)} bytes, '
                       f'header {bytes(data[:4]).hex()})')


def stamp_of(data):
    """``header.stamp`` [ns] of a stamped message's CDR bytes (the header is its first field)."""
    _check(data)
    sec, nsec = _STAMP.unpack_from(data, 4)
    return sec * _NS + nsec


def _skip_string(data, pos):
    """Offset after the CDR string at (aligned) ``pos``."""
    pos = _pad(pos, 4)
    return pos + 4 + _U32.unpack_from(data, pos)[0]


def _read_string(data, pos):
    pos = _pad(pos, 4)
    n = _U32.unpack_from(data, pos)[0]
    return bytes(data[pos + 4:pos + 3 + n]).decode('utf-8'), pos + 4 + n


def _after_header(data):
    return _skip_string(data, 12)


def _image_from_wire(data, name):
    pos = _pad(_after_header(data), 4)
    height, width = _IMAGE_A.unpack_from(data, pos)
    encoding, pos = _read_string(data, pos + 8)
    if encoding != 'rgb8':
        raise ValueError(f'{name}: image encoding {encoding!r}: only rgb8 is supported')
    pos = _pad(pos + 1, 4) + 4                # is_bigendian, step
    n = _U32.unpack_from(data, pos)[0]
    if n != height * width * 3:
        raise ValueError(f'{name}: image data has {n} bytes, expected {height}x{width}x3')
    return np.frombuffer(data, dtype=np.uint8, count=n, offset=pos + 4).reshape(
        height, width, 3).copy()


def state_from_wire(odom, imu, range_array, status, target, image_front=None, image_floor=None,
                    codes=None, last_command=None):
    """Rebuild the StepState of one step from its messages' CDR bytes (stamp from ``odom``).

    Same arguments and result as :func:`uav_common.convert.state_from_messages`, with bytes
    instead of messages. Raises ValueError (:class:`CdrError` for malformed bytes) if the stamps
    differ or a message does not parse.
    """
    stamp = stamp_of(odom)
    for name, data in (('imu', imu), ('range', range_array), ('status', status),
                       ('target', target), ('image_front', image_front),
                       ('image_floor', image_floor), ('codes', codes)):
        if data is not None and stamp_of(data) != stamp:
            raise ValueError(f'{name} stamp {stamp_of(data)} != odom stamp {stamp}')
    try:
        pos = _pad(_skip_string(odom, _after_header(odom)), 8)
        pose = _7D.unpack_from(odom, pos)
        twist = _TWIST.unpack_from(odom, pos + 56 + 288)
        imu_v = _IMU.unpack_from(imu, _pad(_after_header(imu), 8))
        t = _3D.unpack_from(target, _pad(_after_header(target), 8))
        pos = _after_header(range_array)
        ranges = np.empty(RANGE_COUNT, dtype=np.float32)
        for k in range(RANGE_COUNT):
            pos = _pad(_skip_string(range_array, _pad(pos, 4) + 8) + 1, 4)
            ranges[k] = _RANGE_F.unpack_from(range_array, pos)[3]
            pos += 20
        pos = _pad(_after_header(status), 4)
        episode_id, step, collision = _STATUS_A.unpack_from(status, pos)
        collision_with, pos = _read_string(status, pos + 9)
        inside = status[pos] != 0
        distance, clipped = _STATUS_B.unpack_from(status, _pad(pos + 1, 4))
        scenario, _ = _read_string(status, _pad(pos + 1, 4) + 8)
    except struct.error as exc:
        raise CdrError(f'truncated step message: {exc}') from exc
    state = StepState(
        stamp_ns=stamp, episode_id=episode_id, step=step,
        position=np.array(pose[:3]), orientation=np.array(pose[3:]),
        linear_velocity=np.array(twist[:3]), angular_velocity=np.array(imu_v[13:16]),
        linear_acceleration=np.array(imu_v[25:28]), ranges=ranges, target=np.array(t),
        collision=bool(collision), collision_with=collision_with, inside_arena=bool(inside),
        distance_to_target=float(distance), scenario=scenario, clipped_commands=int(clipped),
        last_command=(np.zeros(4, dtype=np.float32) if last_command is None
                      else np.asarray(last_command, dtype=np.float32).copy()))
    if image_front is not None:
        state.image_front = _image_from_wire(image_front, 'image_front')
    if image_floor is not None:
        state.image_floor = _image_from_wire(image_floor, 'image_floor')
    if codes is not None:
        pos = _pad(_after_header(codes), 1) + 2         # code_height, code_width (uint8)
        front, pos = _floats(codes, pos)
        floor, pos = _floats(codes, pos)
        losses = struct.unpack_from('<2f', codes, _pad(pos, 4))
        state.code_front, state.code_floor = front, floor
        state.code_loss = float(np.float32((losses[0] + losses[1]) / 2))
    return state


def _floats(data, pos):
    pos = _pad(pos, 4)
    n = _U32.unpack_from(data, pos)[0]
    return np.frombuffer(data, dtype='<f4', count=n, offset=pos + 4).copy(), pos + 4 + 4 * n


def command_from_wire(data):
    """Return (stamp_ns, PWM (4,) float64) of a uav_msgs/MotorCommand's CDR bytes.

    The payload after the header must be exactly the four float32 values of ``pwm`` (a fixed
    array: no length prefix); anything shorter or longer, e.g. from a client built against
    another definition, raises :class:`CdrError` naming the size and the stamp.
    """
    stamp = stamp_of(data)
    try:
        start = _pad(_after_header(data), 4)
    except (struct.error, IndexError, ValueError) as exc:
        raise CdrError(f'truncated MotorCommand header: {exc}') from exc
    size = len(data) - start
    if size < 16:
        raise CdrError(f'truncated MotorCommand (stamp {stamp} ns): pwm needs 4 float32 '
                       f'values (16 bytes), got {max(size, 0)} bytes')
    if size != 16:
        raise CdrError(f'malformed MotorCommand (stamp {stamp} ns): pwm must be exactly 4 '
                       f'float32 values (16 bytes), got {size} bytes')
    pwm = struct.unpack_from('<4f', data, start)
    return stamp, np.array(pwm, dtype=np.float64)
