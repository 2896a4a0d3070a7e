"""Bag core: definitions, QoS YAML, write/read through rosbags, crash cut and repair, bad input."""
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

from uav_bag import (bag_info, BagError, BagNotFoundError, BagReader, BagWriter,
                     CorruptBagError, default_definitions, DefinitionNotFoundError,
                     dump_qos, parse_qos, QosSpec, read_messages, reindex, repair,
                     WriterConfig)
from uav_bag.config import (parse_remaps, PlaybackClock, PlayerConfig, RecorderConfig,
                            TopicFilter)
from uav_bag.mcap_file import McapFileWriter, scan, ScanResult
from uav_bag.qos_yaml import DURATION_INFINITE_NS

DELIM = '=' * 80 + '\n'
INF = DURATION_INFINITE_NS
QOS = dump_qos([QosSpec(history='unknown', depth=0, deadline_ns=INF, lifespan_ns=INF,
                        liveliness_lease_duration_ns=INF)])


def _share(pkg):
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory(pkg))


def _samples():
    """(topic, type name, message) for every uav_msgs type plus the sim's standard types."""
    from geometry_msgs.msg import PointStamped, PoseStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image, Imu
    from helpers.msg_samples import samples
    out = [(f'/t/{name}', f'uav_msgs/msg/{name}', msg) for name, msg in samples().items()]
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = 'world', 'base_link'
    odom.pose.pose.position.x, odom.twist.twist.angular.z = 1.25, -0.5
    imu = Imu()
    imu.linear_acceleration.z = 9.81
    img = Image()
    img.height, img.width, img.encoding, img.step = 4, 4, 'rgb8', 12
    img.data = bytes(range(48))
    clock = Clock()
    clock.clock.sec = 3
    pose = PoseStamped()
    pose.pose.orientation.w = 1.0
    point = PointStamped()
    point.point.z = 1.7
    for topic, type_name, msg in (('/uav/odom', 'nav_msgs/msg/Odometry', odom),
                                  ('/uav/imu', 'sensor_msgs/msg/Imu', imu),
                                  ('/uav/camera/front/image_raw', 'sensor_msgs/msg/Image', img),
                                  ('/clock', 'rosgraph_msgs/msg/Clock', clock),
                                  ('/uav/pose', 'geometry_msgs/msg/PoseStamped', pose),
                                  ('/uav/target', 'geometry_msgs/msg/PointStamped', point)):
        out.append((topic, type_name, msg))
    return out


def _write_bag(directory, per_topic=20, config=WriterConfig(), t0=1_000_000_000):
    """Write every sample type ``per_topic`` times; returns [(topic, type, bytes, log_time)]."""
    from rclpy.serialization import serialize_message
    writer = BagWriter(str(directory), Path(directory).name, config, {'git_revision': 'abc'})
    written = []
    handles = [(writer.add_topic(topic, type_name, QOS), topic, type_name, msg)
               for topic, type_name, msg in _samples()]
    t = t0
    for i in range(per_topic):
        for handle, topic, type_name, msg in handles:
            if hasattr(msg, 'header'):
                msg.header.stamp.sec = i
            data = serialize_message(msg)
            writer.write(handle, data, t, t - 7, sequence=i)
            written.append((topic, type_name, data, t))
            t += 1000
    writer.close()
    return written


def test_core_never_imports_rclpy():
    code = ('import sys, uav_bag, uav_bag.cli, uav_bag.config;'
            'from uav_bag import repair, read_messages, bag_info;'
            "assert 'rclpy' not in sys.modules, 'rclpy imported'")
    subprocess.run([sys.executable, '-c', code], check=True)


def test_definition_is_rosbag2_concatenation():
    defs = default_definitions()
    text = defs.full_text('uav_msgs/msg/RangeArray')
    parts = text.split('\n' + DELIM)
    own = (_share('uav_msgs') / 'msg' / 'RangeArray.msg').read_text()
    assert parts[0] == own
    names = [p.split('\n', 1)[0] for p in parts[1:]]
    # depth first, each dependency once, in sorted order at each level (rosbag2's std::set)
    assert names == ['MSG: sensor_msgs/Range', 'MSG: std_msgs/Header',
                     'MSG: builtin_interfaces/Time']
    assert parts[1].split('\n', 1)[1] == (_share('sensor_msgs') / 'msg' / 'Range.msg').read_text()
    odom = defs.full_text('nav_msgs/msg/Odometry')
    assert odom.count('MSG: builtin_interfaces/Time') == 1
    assert odom.count('MSG: geometry_msgs/Vector3') == 1
    assert defs.type_hash('uav_msgs/msg/MotorCommand').startswith('RIHS01_')


def test_definition_of_unknown_type_names_it():
    defs = default_definitions()
    with pytest.raises(DefinitionNotFoundError, match='nosuch_msgs'):
        defs.full_text('nosuch_msgs/msg/Thing')
    with pytest.raises(DefinitionNotFoundError, match='NoSuchType'):
        defs.full_text('uav_msgs/msg/NoSuchType')
    with pytest.raises(DefinitionNotFoundError, match='not of the form'):
        defs.full_text('not a type')


def test_qos_yaml_round_trip_and_rosbags_reads_it():
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2.metadata import parse_qos as rosbags_parse_qos
    specs = [QosSpec(depth=5, reliability='best_effort', deadline_ns=1_500_000_000),
             QosSpec(history='unknown', depth=0, durability='transient_local', lifespan_ns=INF)]
    text = dump_qos(specs)
    assert parse_qos(text) == specs
    assert 'reliability: best_effort' in text and 'sec: 1\n    nsec: 500000000' in text
    theirs = rosbags_parse_qos(text)
    assert theirs[0].reliability == QosReliability.BEST_EFFORT
    assert theirs[1].durability == QosDurability.TRANSIENT_LOCAL
    assert theirs[1].lifespan.sec == 9223372036
    assert dump_qos([]) == '' and parse_qos('') == []
    with pytest.raises(ValueError, match='reliability'):
        QosSpec(reliability='sometimes')


def test_rosbags_reads_every_topic_type_and_message(tmp_path):
    from rosbags.highlevel import AnyReader
    from rclpy.serialization import deserialize_message
    bag = tmp_path / 'run_a'
    written = _write_bag(bag, per_topic=15, config=WriterConfig(chunk_size=4096))
    samples = {t: (ty, m) for t, ty, m in _samples()}
    for path in (bag, bag / 'run_a.mcap'):  # the directory (metadata.yaml) and the bare file
        with AnyReader([path]) as reader:
            types = {c.topic: c.msgtype for c in reader.connections}
            assert types == {t: ty for t, (ty, _) in samples.items()}
            counts = {c.topic: c.msgcount for c in reader.connections}
            assert counts == {t: 15 for t in samples}
            got = []
            for conn, stamp, raw in reader.messages():
                got.append((conn.topic, stamp))
                msg = reader.deserialize(raw, conn.msgtype)
                assert msg is not None
            assert got == [(t, s) for t, _, _, s in written]
    from helpers.msg_samples import samples as uav_samples
    with AnyReader([bag]) as reader:
        conn = next(c for c in reader.connections if c.topic == '/t/RangeArray')
        last = [reader.deserialize(r, c.msgtype) for c, _, r in reader.messages([conn])][-1]
        ref = uav_samples()['RangeArray']
        assert last.ranges[3].range == ref.ranges[3].range
        assert last.ranges[3].header.frame_id == 'range_3'
    # our own reader: decoded ROS messages equal what was serialized
    from uav_msgs.msg import MotorCommand
    out = list(read_messages(bag, topics=['/t/MotorCommand']))
    assert len(out) == 15
    ref_bytes = [d for t, _, d, _ in written if t == '/t/MotorCommand']
    assert [deserialize_message(d, MotorCommand) for d in ref_bytes] == [m for _, m, _ in out]
    window = list(read_messages(bag, start_ns=written[30][3], end_ns=written[40][3]))
    assert [(t, s) for t, _, s in window] == [(t, s) for t, _, _, s in written[30:40]]
    dyn = list(read_messages(bag, topics=['/t/MotorCommand'], decode='dynamic'))
    assert list(dyn[0][1].pwm) == list(out[0][1].pwm)
    info = bag_info(bag)
    assert info.complete and info.message_count == len(written)
    assert info.metadata['uav_run']['git_revision'] == 'abc'
    assert 'serialized_metadata' in info.metadata['rosbag2']
    assert info.topics['/t/MotorCommand'].offered_qos_profiles == QOS
    assert info.topics['/t/MotorCommand'].type_hash.startswith('RIHS01_')


def test_chunk_closed_by_age_is_on_disk_before_close(tmp_path):
    path = str(tmp_path / 'f.mcap')
    w = McapFileWriter(path, chunk_size=1 << 20, chunk_max_age_s=0.5)
    sid = w.add_schema('std_msgs/msg/String', 'ros2msg', b'string data\n')
    cid = w.add_channel('/s', sid, 'cdr', {'offered_qos_profiles': ''})
    for i in range(10):
        w.write(cid, 100 + i, 100 + i, b'\x00\x01\x00\x00\x02\x00\x00\x00a\x00')
    assert list(scan(path)) == []  # still in the open chunk
    assert not w.flush_if_due(now=w._chunk_opened + 0.1)
    assert w.flush_if_due(now=w._chunk_opened + 0.6)
    res = ScanResult(path)
    assert [m.log_time for m in scan(path, res)] == list(range(100, 110))
    assert not res.complete and res.channels[cid].topic == '/s'
    w.close()


def test_cut_file_is_repaired_to_every_complete_chunk(tmp_path):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    bag = tmp_path / 'run_c'
    written = _write_bag(bag, per_topic=40, config=WriterConfig(chunk_size=2048))
    full = bag / 'run_c.mcap'
    with open(full, 'rb') as f:
        summary = make_reader(f).get_summary()
    ends = [ci.chunk_start_offset + ci.chunk_length for ci in summary.chunk_indexes]
    assert len(ends) > 5
    data = full.read_bytes()
    for k in (1, len(ends) // 2, len(ends) - 1):
        cut = ends[k] + 37  # inside chunk k + 1 (or its message index)
        part = tmp_path / f'cut_{k}.mcap'
        part.write_bytes(data[:cut])
        complete = sum(1 for e in ends if e <= cut)
        # messages of the complete chunks: the same prefix through the summary's chunk times
        expected = [w for w in written
                    if w[3] <= summary.chunk_indexes[complete - 1].message_end_time]
        info = bag_info(part)
        assert not info.complete and info.message_count == len(expected)
        assert info.problems and str(part) in info.problems[0]
        report = repair(part)
        assert report.messages == len(expected) and report.chunks == complete
        assert report.lost_bytes > 0
        with AnyReader([Path(report.output)]) as reader:
            got = [(c.topic, t, bytes(r)) for c, t, r in reader.messages()]
        assert got == [(t, s, d) for t, _, d, s in expected]
        assert bag_info(report.output).complete


def test_cut_copies_recover_what_the_mcap_stream_reader_recovers(tmp_path):
    """Copies cut at 35, 60 and 90 %: the scan yields exactly the messages that the mcap
    library's StreamReader returns before the cut stops it (the files are the library's)."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    bag = tmp_path / 'run_p'
    _write_bag(bag, per_topic=60, config=WriterConfig(chunk_size=2048))
    data = (bag / 'run_p.mcap').read_bytes()
    for frac in (0.35, 0.60, 0.90):
        part = tmp_path / f'cut_{int(frac * 100)}.mcap'
        part.write_bytes(data[:int(len(data) * frac)])
        library = []
        with open(part, 'rb') as f:
            try:
                for rec in StreamReader(f).records:
                    if isinstance(rec, Message):
                        library.append((rec.channel_id, rec.log_time, bytes(rec.data)))
            except Exception:   # noqa: BLE001 - the cut ends the library's reading
                pass
        res = ScanResult(str(part))
        ours = [(m.channel_id, m.log_time, bytes(m.data)) for m in scan(str(part), res)]
        assert ours == library and len(ours) > 0, frac
        if not res.complete:      # cut before the data section's end (90 %: in the summary)
            assert res.trailing_bytes > 0 and 'byte' in res.problem


def test_repair_in_place_rewrites_metadata(tmp_path):
    from rosbags.highlevel import AnyReader
    bag = tmp_path / 'run_i'
    _write_bag(bag, per_topic=30, config=WriterConfig(chunk_size=2048))
    path = bag / 'run_i.mcap'
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    (bag / 'metadata.yaml').unlink()  # as after a SIGKILL: never written
    report = repair(path, in_place=True)
    assert report.backup.endswith('.bak') and os.path.exists(report.backup)
    with AnyReader([bag]) as reader:
        assert sum(1 for _ in reader.messages()) == report.messages > 0


def test_split_by_size_and_duration(tmp_path):
    from rosbags.highlevel import AnyReader
    bag = tmp_path / 'run_s'
    written = _write_bag(bag, per_topic=60,
                         config=WriterConfig(chunk_size=2048, max_file_bytes=20000))
    files = sorted(p.name for p in bag.glob('*.mcap'))
    assert len(files) > 2 and 'run_s.mcap' in files and 'run_s_1.mcap' in files
    with AnyReader([bag]) as reader:
        assert sum(c.msgcount for c in reader.connections) == len(written)
        assert [t for _, t, _ in reader.messages()] == [w[3] for w in written]
    assert bag_info(bag).message_count == len(written)
    bag2 = tmp_path / 'run_d'
    written = _write_bag(bag2, per_topic=50, config=WriterConfig(max_file_duration_s=2e-4))
    span = written[-1][3] - written[0][3]
    assert len(list(bag2.glob('*.mcap'))) == span // 200_000 + 1
    reindex(str(bag2))
    assert bag_info(bag2).message_count == len(written)


def test_bad_input_names_the_file(tmp_path):
    missing = tmp_path / 'nope.mcap'
    with pytest.raises(BagNotFoundError, match='nope.mcap'):
        bag_info(missing)
    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(b'this is not an mcap file at all')
    with pytest.raises(CorruptBagError, match='garbage.mcap'):
        bag_info(garbage)
    with pytest.raises(CorruptBagError, match='garbage.mcap'):
        repair(garbage)
    assert not (tmp_path / 'garbage.repaired.mcap').exists()
    empty = tmp_path / 'empty_dir'
    empty.mkdir()
    with pytest.raises(BagNotFoundError, match='empty_dir'):
        BagReader(empty)
    with pytest.raises(BagError, match='not importable'):
        from uav_bag import message_class
        message_class('nosuch_msgs/msg/Thing')
    bag = tmp_path / 'run_x'
    _write_bag(bag, per_topic=2)
    with pytest.raises(BagError, match='already holds a bag'):
        BagWriter(str(bag), 'run_x')
    for argv, text in ((['info', str(missing)], 'nope.mcap'),
                       (['repair', str(garbage)], 'garbage.mcap')):
        proc = subprocess.run([sys.executable, '-m', 'uav_bag.cli'] + argv,
                              capture_output=True, text=True)
        assert proc.returncode == 2 and text in proc.stderr, proc.stderr
        assert 'Traceback' not in proc.stderr


def test_cli_info_and_repair(tmp_path):
    bag = tmp_path / 'run_q'
    _write_bag(bag, per_topic=30, config=WriterConfig(chunk_size=2048))
    cut = tmp_path / 'cut.mcap'
    data = (bag / 'run_q.mcap').read_bytes()
    cut.write_bytes(data[:len(data) * 2 // 3])
    cli = [sys.executable, '-m', 'uav_bag.cli']
    out = subprocess.run(cli + ['info', str(bag)], capture_output=True, text=True, check=True)
    assert '/t/MotorCommand' in out.stdout and 'uav_msgs/msg/MotorCommand' in out.stdout
    assert 'Complete:          yes' in out.stdout
    out = subprocess.run(cli + ['info', str(cut)], capture_output=True, text=True, check=True)
    assert 'NO (unfinished' in out.stdout
    out = subprocess.run(cli + ['repair', str(cut)], capture_output=True, text=True, check=True)
    assert 'cut.repaired.mcap' in out.stdout
    assert bag_info(tmp_path / 'cut.repaired.mcap').complete
    shutil.rmtree(bag)


def test_configs_filters_and_pacing():
    f = TopicFilter(['/uav/.*'], ['/uav/camera/.*'])
    assert f('/uav/odom') and not f('/uav/camera/front/image_raw') and not f('/clock')
    assert TopicFilter()('/anything')
    with pytest.raises(ValueError, match='include pattern'):
        TopicFilter(['('])
    with pytest.raises(ValueError, match='queue_depth'):
        RecorderConfig(queue_depth=0)
    with pytest.raises(ValueError, match='compression'):
        WriterConfig(compression='gzip')
    with pytest.raises(ValueError, match='clock_mode'):
        PlayerConfig(clock_mode='wall')
    with pytest.raises(ValueError, match='rate'):
        PlayerConfig(rate=-1.0)
    assert parse_remaps(['/a:=/b', '']) == {'/a': '/b'}
    with pytest.raises(ValueError, match='a=b'):
        parse_remaps(['a=b'])
    clock = PlaybackClock(2.0, first_log_ns=1_000, start_wall_ns=50)
    assert clock.due_wall_ns(1_000) == 50 and clock.due_wall_ns(3_000) == 1_050


def _append_bag(directory, per_topic, t0):
    from rclpy.serialization import serialize_message
    writer = BagWriter(str(directory), Path(directory).name, WriterConfig(), append=True)
    written = []
    for topic, type_name, msg in _samples()[:3]:
        handle = writer.add_topic(topic, type_name, QOS)
        for i in range(per_topic):
            data = serialize_message(msg)
            writer.write(handle, data, t0 + i, t0 + i)
            written.append((topic, data))
    writer.close()
    return writer, written


def test_append_continues_a_bag_in_a_new_file_and_counts_every_message(tmp_path):
    """A resumed run's recorder: the old file is kept as it is, a new file follows it, and
    metadata.yaml, rosbags and the bag reader see both recordings as one bag."""
    from rosbags.highlevel import AnyReader
    bag = tmp_path / 'resumed'
    first = _write_bag(bag, per_topic=5)
    old = (bag / 'resumed.mcap').read_bytes()
    with pytest.raises(BagError, match='already holds a bag'):
        BagWriter(str(bag), 'resumed')
    writer, second = _append_bag(bag, 4, t0=5_000_000_000)
    assert writer.appended_files == 1
    assert (bag / 'resumed.mcap').read_bytes() == old
    assert sorted(p.name for p in bag.glob('*.mcap')) == ['resumed.mcap', 'resumed_1.mcap']
    info = bag_info(bag)
    assert info.message_count == len(first) + len(second) and info.complete
    topic = second[0][0]
    assert info.topics[topic].message_count == 5 + 4
    with AnyReader([bag]) as reader:
        assert sum(c.msgcount for c in reader.connections) == len(first) + len(second)
    # a killed recorder's unfinished file is counted record by record, then appended to
    (bag / 'resumed_1.mcap').write_bytes((bag / 'resumed_1.mcap').read_bytes()[:-600])
    _, third = _append_bag(bag, 2, t0=9_000_000_000)
    assert (bag / 'resumed_2.mcap').is_file()
    assert bag_info(bag).topics[topic].message_count >= 5 + 2


def test_reindex_rebuilds_metadata_from_the_mcap_files_whatever_it_held(tmp_path):
    bag = tmp_path / 'meta'
    written = _write_bag(bag, per_topic=6)
    for bad in ('{not: yaml: [', 'rosbag2_bagfile_information: {relative_file_paths: [x.mcap]}',
                ''):
        (bag / 'metadata.yaml').write_text(bad)
        reindex(str(bag))
        assert bag_info(bag).message_count == len(written)
    (bag / 'metadata.yaml').unlink()
    reindex(str(bag))
    assert bag_info(bag).message_count == len(written)
    # the README's command: ros2 run uav_bag bag reindex <dir>
    (bag / 'metadata.yaml').write_text('{not: yaml: [')
    subprocess.run([sys.executable, '-m', 'uav_bag.cli', 'reindex', str(bag)],
                   capture_output=True, text=True, check=True)
    assert bag_info(bag).message_count == len(written)
    with pytest.raises(CorruptBagError, match='holds no .mcap file'):
        reindex(str(tmp_path))
