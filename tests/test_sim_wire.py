"""uav_common.cdr (step messages as CDR bytes) and lockstep.RawStepCollector.

Checked against rclpy's own serializer: the bytes the sim node publishes must be the messages
of the contract.
"""
import struct
import subprocess
import sys

import numpy as np
import pytest

from uav_common import topics
from uav_common.cdr import (CdrError, clock_bytes, command_bytes, command_from_wire, stamp_of,
                            state_from_wire, WireStepMessages)
from uav_common.convert import state_from_messages, StepMessages
from uav_common.lockstep import RawStepCollector, required_topics, StepCollector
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
    out.append(w.reset(seed=1, scenario='SC0'))
    out[2].collision, out[2].collision_with = True, 'pipe_1'    # strings that move fields
    w.close()
    return out


def test_core_does_not_import_rclpy():
    code = ('import sys, uav_common.cdr, uav_common.lockstep; '
            'sys.exit(int("rclpy" in sys.modules))')
    assert subprocess.run([sys.executable, '-c', code], timeout=60).returncode == 0


def test_wire_bytes_are_the_contract_messages(states):
    from rclpy.serialization import deserialize_message, serialize_message
    msgs = StepMessages(range_fov=0.5236, range_max=3.0, images=True, focal_px=55.4)
    wire = WireStepMessages(range_fov=0.5236, range_max=3.0, images=True, focal_px=55.4)
    assert [t for t, _ in wire.topics()] == [t for t, _ in msgs.items()]
    for state in states:
        msgs.fill(state)
        payloads = wire.fill(state)
        for (topic, msg), (_, msg_type), data in zip(msgs.items(), wire.topics(), payloads):
            assert isinstance(data, bytes) and stamp_of(data) == state.stamp_ns, topic
            # through rclpy's serializer both ways: float32 fields rounded the same, padding
            # bytes ignored (rmw leaves them uninitialised)
            expected = deserialize_message(serialize_message(msg), msg_type)
            assert deserialize_message(data, msg_type) == expected, topic
        kwargs = {k: (serialize_message(v) if v is not None else None)
                  for k, v in msgs.as_kwargs().items()}
        _assert_states_equal(state, state_from_wire(last_command=state.last_command, **kwargs))
        _assert_states_equal(
            state_from_messages(last_command=state.last_command, **msgs.as_kwargs()),
            state_from_wire(last_command=state.last_command,
                            **dict(zip(('odom', 'imu', 'range_array', 'status', 'target'),
                                       (payloads[0], payloads[2], payloads[3], payloads[4],
                                        payloads[5]))),
                            image_front=payloads[6], image_floor=payloads[8]))


def test_clock_and_command_bytes():
    from rclpy.serialization import deserialize_message, serialize_message
    from rosgraph_msgs.msg import Clock
    from uav_msgs.msg import MotorCommand
    clock = deserialize_message(clock_bytes(12_345_678_901), Clock)
    assert (clock.clock.sec, clock.clock.nanosec) == (12, 345_678_901)
    cmd = deserialize_message(command_bytes(50_000_000, [1.0, 2.5, 100.0, 0.0]), MotorCommand)
    assert cmd.header.frame_id == topics.FRAME_BASE and cmd.header.stamp.nanosec == 50_000_000
    assert cmd.pwm.tolist() == [1.0, 2.5, 100.0, 0.0]
    ref = MotorCommand()
    ref.header.stamp.sec, ref.header.stamp.nanosec = 3, 7
    ref.pwm[:] = [float('nan'), 1.0, 2.0, 3.0]
    stamp, pwm = command_from_wire(serialize_message(ref))
    assert stamp == 3_000_000_007 and pwm.dtype == np.float64
    assert np.isnan(pwm[0]) and pwm[1:].tolist() == [1.0, 2.0, 3.0]


def test_malformed_bytes_are_rejected(states):
    wire = WireStepMessages(range_fov=0.5, range_max=3.0)
    odom, _, imu, rng, status, target = wire.fill(states[1])
    with pytest.raises(CdrError, match='not a little-endian CDR'):
        stamp_of(b'\x00\x00\x00\x00' + odom[4:])
    with pytest.raises(CdrError, match='truncated'):
        state_from_wire(odom=odom, imu=imu, range_array=rng[:40], status=status, target=target)
    with pytest.raises(CdrError, match='truncated MotorCommand'):
        command_from_wire(command_bytes(0, [0.0] * 4)[:24])
    # a command with 5 or 0 floats (a client built against another definition, or raw CDR)
    # is refused by name and size; it is never read past its end
    good = command_bytes(7, [1.0] * 4)
    with pytest.raises(CdrError, match=r'exactly 4 float32 values \(16 bytes\), got 20 bytes'):
        command_from_wire(good + struct.pack('<f', 5.0))
    with pytest.raises(CdrError, match=r'stamp 7 ns.*got 4 bytes'):
        command_from_wire(good[:-16] + struct.pack('<I', 0))
    newer = wire.fill(states[2])
    with pytest.raises(ValueError, match='imu stamp'):
        state_from_wire(odom=odom, imu=newer[2], range_array=rng, status=status, target=target)


def test_raw_collector_matches_message_collector(states):
    from rclpy.serialization import serialize_message
    req = required_topics(images=True)
    raw, plain = RawStepCollector(req), StepCollector(req)
    msgs = StepMessages(range_fov=0.5, range_max=3.0, images=True)
    for state in states[1:3]:
        msgs.fill(state)
        done_raw = done_plain = None
        for topic, msg in reversed(msgs.items()):        # any order
            done_raw = raw.add(topic, serialize_message(msg), 1.0) or done_raw
            done_plain = plain.add(topic, msg, 1.0) or done_plain
        assert done_raw is not None and done_plain is not None
        _assert_states_equal(done_plain, done_raw)
    assert raw.completed == 2 and raw.last_stamp_ns == states[2].stamp_ns
    # an old stamp is ignored, exactly like the message collector
    msgs.fill(states[1])
    assert raw.add(topics.ODOM, serialize_message(msgs.odom), 2.0) is None
    assert raw.pending() == []


def test_codes_parse_like_messages(states):
    from rclpy.serialization import serialize_message
    from uav_msgs.msg import ImageCodes
    msgs = StepMessages(range_fov=0.5, range_max=3.0)
    msgs.fill(states[1])
    codes = ImageCodes()
    codes.header = msgs.odom.header
    codes.code_height = codes.code_width = 2
    codes.front = [0.5, -1.25, 3.0, 1e-3]
    codes.floor = [2.0, 0.0, -0.5, 7.5]
    codes.front_loss, codes.floor_loss = 0.125, 0.0625
    ref = state_from_messages(codes=codes, **msgs.as_kwargs())
    kwargs = {k: (serialize_message(v) if v is not None else None)
              for k, v in msgs.as_kwargs().items()}
    _assert_states_equal(ref, state_from_wire(codes=serialize_message(codes), **kwargs))
