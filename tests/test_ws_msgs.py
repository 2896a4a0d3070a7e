"""uav_msgs: built by colcon, importable, round-tripped in-process and between two processes."""
import sys

import numpy as np
import pytest

from conftest import ROOT, spin_until
from helpers.msg_samples import reset_request, samples

TYPES = ('MotorCommand', 'RangeArray', 'ImageCodes', 'VehicleStatus', 'EpisodeReport')


def _equal(a, b):
    # field-wise (CDR padding bytes are not deterministic, so bytes are not compared)
    return a == b


def test_uav_msgs_comes_from_the_colcon_install():
    import uav_msgs
    assert str(ROOT / 'install' / 'uav_msgs') in uav_msgs.__file__


@pytest.mark.parametrize('name', TYPES)
def test_every_message_has_a_version_and_serializes_exactly(name):
    from rclpy.serialization import deserialize_message, serialize_message
    import uav_msgs.msg as m
    cls = getattr(m, name)
    assert cls.MESSAGE_VERSION == 1
    msg = samples()[name]
    back = deserialize_message(serialize_message(msg), cls)
    assert back == msg


def test_fixed_size_fields_are_fixed():
    from uav_msgs.msg import MotorCommand, RangeArray
    m = MotorCommand()
    assert m.pwm.shape == (4,) and m.pwm.dtype == np.float32
    fields = MotorCommand.get_fields_and_field_types()
    assert fields['pwm'] == 'float[4]'
    assert RangeArray.get_fields_and_field_types()['ranges'] == 'sensor_msgs/Range[10]'
    assert len(RangeArray().ranges) == RangeArray.SENSOR_COUNT == 10


def test_every_field_is_documented_with_a_comment():
    """Each field line of each .msg/.srv is preceded by a comment line with a unit or range."""
    for path in sorted((ROOT / 'src' / 'uav_msgs').glob('*/*.*')):
        if path.suffix not in ('.msg', '.srv'):
            continue
        lines = path.read_text().splitlines()
        for i, line in enumerate(lines):
            text = line.strip()
            if not text or text.startswith('#') or text == '---' or '=' in text.split('#')[0]:
                continue
            prev = lines[i - 1].strip() if i else ''
            assert prev.startswith('#'), f'{path.name}:{i + 1} field without comment: {text}'


@pytest.mark.ros
def test_messages_and_service_round_trip_between_two_processes(spawn, ros_node):
    import uav_msgs.msg as m
    from uav_msgs.srv import ResetEpisode
    from uav_common.qos import command_qos

    echo = spawn([sys.executable, str(ROOT / 'tests' / 'helpers' / 'echo_node.py')])
    echo.wait_line('echo ready', timeout=30)
    node = ros_node('rt_client')
    sent = samples()
    got, got_raw, pubs = {}, {}, {}
    for name in TYPES:
        cls = getattr(m, name)
        pubs[name] = node.create_publisher(cls, f'rt/in/{name}', command_qos())
        node.create_subscription(cls, f'rt/out/{name}',
                                 lambda msg, n=name: got.setdefault(n, msg), command_qos())
        node.create_subscription(cls, f'rt/raw_out/{name}',
                                 lambda data, n=name: got_raw.setdefault(n, data),
                                 command_qos(), raw=True)
    assert spin_until(node, lambda: all(p.get_subscription_count() >= 2 for p in pubs.values())
                      and all(node.count_publishers(f'rt/raw_out/{n}') for n in TYPES), 30), \
        'echo process was not discovered'
    # publish serialized bytes for half the types, typed messages for the others
    from rclpy.serialization import deserialize_message, serialize_message
    for i, name in enumerate(TYPES):
        pubs[name].publish(serialize_message(sent[name]) if i % 2 else sent[name])
    assert spin_until(node, lambda: len(got) == len(TYPES) and len(got_raw) == len(TYPES), 30), \
        f'missing echoes: typed {sorted(got)}, raw {sorted(got_raw)}'
    for name in TYPES:
        cls = getattr(m, name)
        assert _equal(got[name], sent[name]), name
        assert isinstance(got_raw[name], bytes), name
        assert _equal(deserialize_message(got_raw[name], cls), sent[name])

    client = node.create_client(ResetEpisode, 'rt/reset')
    assert spin_until(node, client.service_is_ready, 30)
    future = client.call_async(reset_request())
    assert spin_until(node, future.done, 30)
    resp = future.result()
    assert resp.success and resp.message == 'seed=0 scenario=SC1'
    assert resp.episode_id == 41 and resp.stamp.sec == 77
    assert resp.start_pose == reset_request().start_pose and resp.target == reset_request().target
