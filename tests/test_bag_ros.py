"""Recorder and player as real processes over DDS: record, read with rosbags, kill -9, replay."""
from pathlib import Path
import signal
import time

import pytest

from conftest import Proc, ROOT, spin_until
from uav_bag import bag_info, BagReader, repair
from uav_bag.mcap_file import scan

pytestmark = pytest.mark.ros

ROUNDS = 30
PREFIX = '/bagtest'


def _reliable(depth=200):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE)


def _context_node(name):
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx)
    return ctx, rclpy.create_node(name, context=ctx)


def _close(ctx, node):
    import rclpy
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def _recorder(out_dir, run, *extra):
    # the shipped config first (it must load), then this test's overrides
    return Proc(['ros2', 'run', 'uav_bag', 'recorder', '--ros-args',
                 '--params-file', str(ROOT / 'config' / 'recorder.yaml'),
                 '-p', f'output_dir:={out_dir}', '-p', f'run_name:={run}', *extra])


def _wait_subscribed(node, proc, pubs, timeout=30.0):
    for topic in pubs:
        proc.wait_line(f'recording {topic} ', timeout)
    ok = spin_until(node, lambda: all(p.get_subscription_count() > 0 for p in pubs.values()),
                    timeout)
    lonely = [t for t, p in pubs.items() if not p.get_subscription_count()]
    assert ok, f'recorder never matched {lonely}'


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """A recorder run over every sample type, the demo talker and a topic that appears late."""
    from rclpy.duration import Duration
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    from test_bag_core import _samples
    out = tmp_path_factory.mktemp('bags')
    rec = _recorder(out, 'rec', '-p', 'chunk_max_age_s:=0.2')
    talker = Proc(['ros2', 'run', 'uav_common', 'demo_talker'])
    ctx, node = _context_node('bag_test_pub')
    published = []
    try:
        rec.wait_line('recording to', 30)
        samples = [(PREFIX + t, ty, m) for t, ty, m in _samples()]
        pubs = {t: node.create_publisher(type(m), t, _reliable()) for t, _, m in samples}
        _wait_subscribed(node, rec, pubs)
        for i in range(ROUNDS):
            for topic, type_name, msg in samples:
                if hasattr(msg, 'header'):
                    msg.header.stamp.sec = i
                pubs[topic].publish(msg)
                published.append((topic, type_name, serialize_message(msg)))
        late = node.create_publisher(String, PREFIX + '/late', _reliable())
        _wait_subscribed(node, rec, {PREFIX + '/late': late})
        for i in range(5):
            msg = String(data=f'late {i}')
            late.publish(msg)
            published.append((PREFIX + '/late', 'std_msgs/msg/String', serialize_message(msg)))
        for pub in list(pubs.values()) + [late]:
            assert pub.wait_for_all_acked(Duration(seconds=10))
        talker.wait_line('published 11 commands', 30)
        time.sleep(0.3)  # the recorder drains what was acknowledged into its queues
        rec.signal(signal.SIGINT)
        assert rec.wait(20) == 0, rec.output
        assert 'closed' in rec.output
    finally:
        _close(ctx, node)
        talker.signal(signal.SIGINT)
        talker.wait(10)
        rec.kill()
    return {'bag': out / 'rec', 'published': published, 'recorder_output': rec.output}


def test_rosbags_lists_every_topic_and_decodes_every_message(recorded):
    from rosbags.highlevel import AnyReader
    bag, published = recorded['bag'], recorded['published']
    assert (bag / 'rec.mcap').exists() and (bag / 'metadata.yaml').exists()
    expected_types = {t: ty for t, ty, _ in published}
    expected_counts = {}
    for t, _, _ in published:
        expected_counts[t] = expected_counts.get(t, 0) + 1
    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
        for topic, type_name in expected_types.items():
            assert types.get(topic) == type_name, topic
            assert counts[topic] == expected_counts[topic], topic  # nothing dropped
        assert types['/motors/command'] == 'uav_msgs/msg/MotorCommand'
        assert counts['/motors/command'] >= 11
        by_topic, stamps, last_log = {}, {}, 0
        for conn, log_time, raw in reader.messages():
            assert log_time >= last_log  # ordered
            last_log = log_time
            msg = reader.deserialize(raw, conn.msgtype)  # every message decodes
            by_topic.setdefault(conn.topic, []).append(bytes(raw))
            if conn.topic.startswith(PREFIX) and hasattr(msg, 'header'):
                stamps.setdefault(conn.topic, []).append(msg.header.stamp.sec)
    # decoded equality: CDR padding bytes are not defined, so bytes may differ
    from rclpy.serialization import deserialize_message
    from uav_bag import message_class
    for topic, type_name in expected_types.items():
        cls = message_class(type_name)
        assert [deserialize_message(d, cls) for d in by_topic[topic]] == \
            [deserialize_message(d, cls) for t, _, d in published if t == topic], topic
    for topic, secs in stamps.items():
        assert secs == list(range(ROUNDS)), topic
    info = bag_info(bag)
    assert info.complete and info.metadata['uav_run']['run_name'] == 'rec'
    qos = info.topics[PREFIX + '/t/MotorCommand'].offered_qos_profiles
    assert 'reliability: reliable' in qos and 'durability: volatile' in qos


def test_player_replays_the_run_in_order(recorded):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from uav_bag import message_class
    bag, published = recorded['bag'], recorded['published']
    ctx, node = _context_node('bag_test_sub')
    got = []
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE)
    try:
        for topic, type_name in {t: ty for t, ty, _ in published}.items():
            node.create_subscription(
                message_class(type_name), '/replay' + topic,
                lambda data, info, t=topic: got.append((info['source_timestamp'], t, data)),
                qos, raw=True)
        remaps = [f'{t}:=/replay{t}' for t in sorted({t for t, _, _ in published})]
        player = Proc(['ros2', 'run', 'uav_bag', 'player', '--ros-args',
                       '-p', f'bag:={bag}', '-p', 'rate:=0.0',
                       '-p', f"include:=['{PREFIX}/.*']",
                       '-p', f'remap:={remaps}'.replace(' ', ''),
                       '-p', 'wait_timeout_s:=20.0'])
        try:
            ok = spin_until(node, lambda: len(got) >= len(published) or
                            player.popen.poll() is not None and len(got) >= len(published), 60)
            assert ok, f'got {len(got)} of {len(published)}; player:\n{player.output[-3000:]}'
            assert player.wait(20) == 0, player.output
            assert f'playback finished: {len(published)} messages' in player.output
        finally:
            player.kill()
    finally:
        _close(ctx, node)
    got.sort(key=lambda g: g[0])  # the player's send times: its publish order
    in_bag = [(m.topic, m.data) for m in BagReader(bag).raw_messages()
              if m.topic.startswith(PREFIX)]
    assert [t for t, _ in in_bag] == [t for t, _, _ in published]
    assert [(t, d) for _, t, d in got] == in_bag  # the very bytes, in the bag's order


def test_kill9_leaves_every_complete_chunk_and_repair_recovers_it(tmp_path):
    from rclpy.duration import Duration
    from rclpy.serialization import serialize_message
    from rosbags.highlevel import AnyReader
    from uav_msgs.msg import MotorCommand
    # take_period_s 0: the one-callback-per-message path (the fixture covers the timed takes)
    rec = _recorder(tmp_path, 'k9', '-p', 'chunk_max_age_s:=0.3', '-p', 'chunk_size:=4096',
                    '-p', f"include:=['{PREFIX}/k9']", '-p', 'take_period_s:=0.0')
    ctx, node = _context_node('bag_test_k9')
    sent = []
    try:
        rec.wait_line('recording to', 30)
        pub = node.create_publisher(MotorCommand, PREFIX + '/k9', _reliable(1000))
        _wait_subscribed(node, rec, {PREFIX + '/k9': pub})
        msg = MotorCommand()

        def burst(n):
            for _ in range(n):
                msg.header.stamp.sec = len(sent)
                msg.pwm[:] = len(sent) % 100
                pub.publish(msg)
                sent.append(serialize_message(msg))
            assert pub.wait_for_all_acked(Duration(seconds=10))

        burst(100)
        path = str(tmp_path / 'k9' / 'k9.mcap')
        deadline = time.monotonic() + 15
        while sum(1 for _ in scan(path)) < 100:  # the aged chunk reaches the disk
            assert time.monotonic() < deadline, 'first burst never reached the file'
            time.sleep(0.05)
        burst(400)
        rec.kill()  # SIGKILL: no chance to finish the file
    finally:
        _close(ctx, node)
        rec.kill()
    info = bag_info(path)
    assert not info.complete
    from rclpy.serialization import deserialize_message
    on_disk = [m.data for m in scan(path)]
    assert len(on_disk) >= 100
    assert [deserialize_message(d, MotorCommand) for d in on_disk] == \
        [deserialize_message(d, MotorCommand) for d in sent[:len(on_disk)]]
    report = repair(path)
    assert report.messages == len(on_disk)
    with AnyReader([Path(report.output)]) as reader:
        conn = next(c for c in reader.connections if c.topic == PREFIX + '/k9')
        assert conn.msgtype == 'uav_msgs/msg/MotorCommand'
        got = [bytes(r) for _, _, r in reader.messages([conn])]
        assert [reader.deserialize(r, conn.msgtype).header.stamp.sec for r in got] == \
            list(range(len(on_disk)))
    assert got == on_disk
    assert len(list(BagReader(report.output).raw_messages())) == len(on_disk)


def test_exclude_regexes_keep_topics_out_of_the_bag_and_win_over_include(tmp_path):
    """A recorder ``exclude`` regex keeps its topics out of the bag, the others are recorded.

    config/recorder.yaml's ``exclude``: a topic matching an exclude regex is never recorded,
    even where an include regex matches it too; the other included topics are.
    """
    from rclpy.duration import Duration
    from std_msgs.msg import String
    rec = _recorder(tmp_path, 'ex', '-p', f"include:=['{PREFIX}/ex/.*']",
                    '-p', f"exclude:=['{PREFIX}/ex/drop.*','{PREFIX}/ex/other']")
    ctx, node = _context_node('bag_test_ex')
    names = ('keep', 'keep2', 'drop', 'drop_too', 'other')
    try:
        rec.wait_line('recording to', 30)
        # the excluded publishers come first: they are in the graph before the recorder
        # subscribes to the kept ones
        pubs = {n: node.create_publisher(String, f'{PREFIX}/ex/{n}', _reliable())
                for n in reversed(names)}
        kept = {f'{PREFIX}/ex/{n}': pubs[n] for n in ('keep', 'keep2')}
        _wait_subscribed(node, rec, kept)
        for i in range(10):
            for n, pub in pubs.items():
                pub.publish(String(data=f'{n} {i}'))
        for pub in kept.values():
            assert pub.wait_for_all_acked(Duration(seconds=10))
        time.sleep(0.3)  # the recorder drains what was acknowledged into its queues
        subscribed = [n for n in names if pubs[n].get_subscription_count()]
        assert subscribed == ['keep', 'keep2'], subscribed   # nobody took the excluded ones
        rec.signal(signal.SIGINT)
        assert rec.wait(20) == 0, rec.output
    finally:
        _close(ctx, node)
        rec.kill()
    info = bag_info(tmp_path / 'ex')
    assert info.complete
    assert sorted(info.topics) == sorted(kept), sorted(info.topics)
    assert all(info.topics[t].message_count == 10 for t in kept)
    assert 'recording /bagtest/ex/drop' not in rec.output
    assert 'recording /bagtest/ex/other' not in rec.output


def test_missing_bag_and_parameter_typo_are_named(tmp_path):
    missing = tmp_path / 'nothing_here'
    player = Proc(['ros2', 'run', 'uav_bag', 'player', '--ros-args', '-p', f'bag:={missing}'])
    typo = _recorder(tmp_path, 'typo', '-p', 'chunk_sise:=1000')
    try:
        assert player.wait(30) != 0
        assert 'nothing_here' in player.output and 'does not exist' in player.output
        assert typo.wait(30) == 2, typo.output[-2000:]   # bad input: exit 2, one line
        assert "unknown parameters ['chunk_sise']" in typo.output
        assert 'Traceback' not in typo.output
    finally:
        player.kill()
        typo.kill()


def test_player_loops_and_publishes_clock_from_log_time(tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from uav_msgs.msg import MotorCommand
    from uav_bag import BagWriter
    from uav_common.qos import clock_qos
    writer = BagWriter(str(tmp_path / 'loop'), 'loop')
    cmd_h = writer.add_topic(PREFIX + '/cmd', 'uav_msgs/msg/MotorCommand')
    clock_h = writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    t0 = 5_000_000_000
    log_times = [t0 + 20_000_000 * i for i in range(10)]
    recorded_clock = Clock()
    recorded_clock.clock.sec = 777
    for i, t in enumerate(log_times):
        msg = MotorCommand()
        msg.header.stamp.sec = i
        writer.write(cmd_h, serialize_message(msg), t)
        writer.write(clock_h, serialize_message(recorded_clock), t + 1)
    writer.close()
    ctx, node = _context_node('bag_test_loop')
    cmds, clocks = [], []
    node.create_subscription(MotorCommand, PREFIX + '/cmd',
                             lambda m: cmds.append(m.header.stamp.sec),
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(Clock, '/clock',
                             lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
                             clock_qos())
    player = Proc(['ros2', 'run', 'uav_bag', 'player', '--ros-args',
                   '-p', f'bag:={tmp_path / "loop"}', '-p', 'rate:=2.0', '-p', 'loop:=true',
                   '-p', 'clock_mode:=log_time', '-p', 'wait_timeout_s:=20.0'])
    try:
        assert spin_until(node, lambda: len(cmds) >= 25, 60), \
            f'got {cmds}; player:\n{player.output[-3000:]}'
        player.signal(signal.SIGINT)
        assert player.wait(20) == 0, player.output
        # its parameter-service thread stops with it, quietly
        assert 'Traceback' not in player.output and 'ERROR' not in player.output, player.output
    finally:
        player.kill()
        _close(ctx, node)
    assert cmds[:25] == (list(range(10)) * 3)[:25]  # the bag again and again, in order
    assert clocks and set(clocks) <= set(log_times)  # /clock from log times
    assert 777 * 10**9 not in clocks  # the recorded /clock is not replayed in this mode


@pytest.mark.ros
def test_soak_script_counts_every_message_and_reports_memory_and_rate(tmp_path):
    """scripts/soak.py (the README's soak figure) on a short run: per-window lines, RSS of the
    sim, the recorder and the client, and zero messages missing from the bag per topic."""
    import json
    import subprocess
    import sys
    from conftest import ROOT
    out = tmp_path / 'soak.json'
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'soak.py'), '--minutes',
                          '0.35', '--window-s', '5', '--json', str(out), '--workdir',
                          str(tmp_path / 'work')], capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    assert 'messages missing from the bag: 0' in res.stdout
    data = json.loads(out.read_text())
    assert len(data['windows']) >= 3 and set(data['rss_growth_pct']) == {'sim', 'recorder',
                                                                         'client'}
    topics = {r['topic']: r for r in data['topics']}
    assert {'/uav/odom', '/uav/motors/command', '/uav/range'} <= set(topics)
    assert all(r['published'] > 1000 and r['missing'] == 0 for r in topics.values())


@pytest.mark.ros
def test_a_recorded_pid_run_has_every_command_in_its_bag(spawn, tmp_path):
    """sim + recorder + pid started together by the launcher: the pid node waits until the
    recorder records, so the bag holds every command of its episodes (none lost at start)."""
    import re
    import yaml
    from conftest import ROOT
    from uav_bag import bag_info

    def node(pkg, exe, name, params, **extra):
        return {'node': dict({'pkg': pkg, 'exec': exe, 'name': name, 'namespace': 'rec',
                              'param': [{'name': k, 'value': v} for k, v in params.items()]},
                             **extra)}
    graph = {'launch': [
        {'set_parameter': {'name': 'use_sim_time', 'value': 'true'}},
        node('uav_sim', 'sim_node', 'sim', {'rangers': False}),
        node('uav_bag', 'recorder', 'recorder', {'output_dir': str(tmp_path / 'bags'),
                                                 'run_name': 'pid'}),
        node('uav_agent', 'pid', 'pid', {'episodes': 2}, on_exit='shutdown')]}
    path = tmp_path / 'graph.yaml'
    path.write_text(yaml.safe_dump(graph))
    launch = spawn([str(ROOT / 'install/uav_common/lib/uav_common/launch'), str(path)],
                   cwd=tmp_path)
    assert launch.wait(180) == 0, launch.output[-3000:]
    steps = [int(n) for n in re.findall(r'episode \d+: (\d+) steps', launch.output)]
    assert len(steps) == 2, launch.output[-3000:]
    info = bag_info(tmp_path / 'bags' / 'pid')
    assert info.topics['/rec/motors/command'].message_count == sum(steps)
    assert info.topics['/rec/odom'].message_count == sum(steps) + 2     # + the two step-0s
    # the recorder's helper node is not renamed by the launcher's __node remap
    assert 'Publisher already registered' not in launch.output, launch.output[-3000:]
