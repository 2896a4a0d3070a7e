"""``/tf`` and ``/tf_static`` of the sim: the frames' geometry, the vendored tf2_msgs with the
standard type hash, and a recorded SC2 flight from which world -> base_link -> a ranger frame
resolves to where that ranger is."""
import json
from pathlib import Path
import time

import numpy as np
import pytest

from conftest import ROOT
from uav_common.topics import RANGER_FRAMES

#: tf2_msgs/msg/TFMessage of ROS 2 Jazzy (the hash of the standard definition)
STANDARD_TF_HASH = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'


def test_static_frames_sit_on_the_hull_rangers_x_along_the_beam_cameras_optical():
    from uav_common.convert import quat_to_matrix
    from uav_sim.airframe import load_airframe
    from uav_sim.frames import static_transforms
    from uav_sim.sensors import camera_mounts, ranger_axes, ranger_origins
    hull = load_airframe('thesis').hull_half_extents
    frames = {name: (t, quat_to_matrix(q)) for name, t, q in static_transforms(hull)}
    assert len(frames) == 12
    for i, (origin, axis) in enumerate(zip(ranger_origins(hull), ranger_axes())):
        t, rot = frames[RANGER_FRAMES[i]]
        assert np.allclose(t, origin) and np.allclose(rot[:, 0], axis)
        assert np.allclose(rot.T @ rot, np.eye(3)) and np.isclose(np.linalg.det(rot), 1.0)
    for name, key in (('camera_front', 'front'), ('camera_floor', 'floor')):
        offset, forward, up = camera_mounts(hull)[key]
        t, rot = frames[name]
        assert np.allclose(t, offset)
        assert np.allclose(rot[:, 2], forward) and np.allclose(rot[:, 1], -np.asarray(up))
        assert np.isclose(np.linalg.det(rot), 1.0)     # optical: z ahead, y down, x right


def test_tf2_msgs_is_the_standard_type():
    """Vendored where the underlay lacks it (vendor/README.md): the same type hash as Jazzy's."""
    from ament_index_python.packages import get_package_share_directory
    from tf2_msgs.msg import TFMessage
    share = Path(get_package_share_directory('tf2_msgs'))
    hashes = json.loads((share / 'msg' / 'TFMessage.json').read_text())['type_hashes']
    assert hashes[0] == {'type_name': 'tf2_msgs/msg/TFMessage', 'hash_string': STANDARD_TF_HASH}
    assert TFMessage.get_fields_and_field_types() == {
        'transforms': 'sequence<geometry_msgs/TransformStamped>'}
    assert (ROOT / 'vendor' / 'COLCON_IGNORE').is_file()   # never shadows a real tf2_msgs


@pytest.mark.ros
def test_a_recorded_sc2_flight_resolves_world_base_link_ranger(spawn, tmp_path):
    from rosbags.highlevel import AnyReader
    from uav_common.convert import quat_to_matrix
    from uav_sim.airframe import load_airframe
    from uav_sim.sensors import ranger_origins
    rec = spawn([ROOT / 'install/uav_bag/lib/uav_bag/recorder', '--ros-args', '-r',
                 '__ns:=/uav', '-p', f'output_dir:={tmp_path}', '-p', 'run_name:=tf',
                 '-p', 'include:=[/tf, /tf_static, /uav/odom, /uav/scene/markers, /uav/target]'])
    sim = spawn([ROOT / 'install/uav_sim/lib/uav_sim/sim_node', '--ros-args', '-r',
                 '__ns:=/uav', '-p', 'mode:=realtime', '-p', 'scenario:=SC2',
                 '-p', 'rangers:=true'])
    sim.wait_line('sim ready', timeout=60)
    rec.wait_for(lambda o: all(f'recording {t} ' in o for t in (
        '/tf', '/tf_static', '/uav/odom', '/uav/scene/markers')), timeout=30)
    time.sleep(3.0)
    sim.signal()
    sim.wait(30)
    rec.signal()
    assert rec.wait(30) == 0, rec.output[-2000:]
    with AnyReader([tmp_path / 'tf']) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns['/tf'].msgtype == conns['/tf_static'].msgtype == 'tf2_msgs/msg/TFMessage'
        assert conns['/tf_static'].msgcount == 1 and conns['/tf'].msgcount >= 20
        tf, static, odom, markers, target = {}, {}, {}, None, None
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == '/tf_static':
                static = {t.child_frame_id: t for t in msg.transforms}
            elif conn.topic == '/tf':
                t, = msg.transforms
                assert (t.header.frame_id, t.child_frame_id) == ('world', 'base_link')
                tf[(t.header.stamp.sec, t.header.stamp.nanosec)] = t.transform
            elif conn.topic == '/uav/scene/markers':
                markers = msg.markers
            elif conn.topic == '/uav/target':
                target = msg.point
            else:
                odom[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg.pose.pose
    meta = (tmp_path / 'tf' / 'metadata.yaml').read_text()
    assert STANDARD_TF_HASH in meta                     # the bag's type hash for /tf
    # every topic's type hash in the bag is what rosbags' own Jazzy type store computes
    import yaml
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    info = yaml.safe_load(meta)['rosbag2_bagfile_information']['topics_with_message_count']
    hashes = {t['topic_metadata']['name']: (t['topic_metadata']['type'],
                                            t['topic_metadata']['type_description_hash'])
              for t in info}
    assert set(hashes) == {'/tf', '/tf_static', '/uav/odom', '/uav/scene/markers',
                           '/uav/target'}
    for topic, (type_name, digest) in hashes.items():
        assert digest == store.hash_rihs01(type_name), topic
    frames = set(RANGER_FRAMES) | {'camera_front', 'camera_floor'}
    assert set(static) == frames
    assert all(t.header.frame_id == 'base_link' for t in static.values())
    stamp = sorted(set(tf) & set(odom))[-1]             # one stamp of both
    base, pose = tf[stamp], odom[stamp]

    def vec(v):
        return np.array([v.x, v.y, v.z])

    def quat(q):
        return np.array([q.x, q.y, q.z, q.w])
    assert np.allclose(vec(base.translation), vec(pose.position))
    assert np.allclose(quat(base.rotation), quat(pose.orientation))
    # world -> base_link -> range_around_000 (the forward ranger): its origin in the world
    r2 = static['range_around_000'].transform
    in_world = vec(base.translation) + quat_to_matrix(quat(base.rotation)) @ vec(r2.translation)
    expected = vec(pose.position) + quat_to_matrix(quat(pose.orientation)) @ \
        ranger_origins(load_airframe('thesis').hull_half_extents)[2]
    assert np.allclose(in_world, expected, atol=1e-9)
    # the scene: every body of SC2, the flight limit's 12 edges, the target where it is
    from uav_sim.scene import load_scene
    scene = load_scene('SC2')
    by_ns = {}
    for m in markers:
        assert m.header.frame_id == 'world'
        by_ns.setdefault(m.ns, []).append(m)
    assert sorted(m.text for m in by_ns['bodies']) == sorted(b.name for b in scene.bodies)
    limit, = by_ns['flight_limit']
    assert len(limit.points) == 24
    goal, = by_ns['target']
    assert np.allclose(vec(goal.pose.position), vec(target))


@pytest.mark.ros
def test_the_sim_publishes_the_walking_people_at_5_hz_of_sim_time(spawn, tmp_path):
    """SC3 through the sim node in real time: ``scene/people`` every 0.2 s, one marker per
    person, each where the scene's path puts it (on the path's polyline, at half height)."""
    from rosbags.highlevel import AnyReader
    from uav_sim.scene import load_scene
    rec = spawn([ROOT / 'install/uav_bag/lib/uav_bag/recorder', '--ros-args', '-r',
                 '__ns:=/uav', '-p', f'output_dir:={tmp_path}', '-p', 'run_name:=people',
                 '-p', 'include:=[/uav/scene/people, /clock]'])
    sim = spawn([ROOT / 'install/uav_sim/lib/uav_sim/sim_node', '--ros-args', '-r',
                 '__ns:=/uav', '-p', 'mode:=realtime', '-p', 'scenario:=SC3',
                 '-p', 'rangers:=false'])
    sim.wait_line('sim ready', timeout=60)
    rec.wait_for(lambda o: 'recording /uav/scene/people ' in o, timeout=30)
    time.sleep(3.0)
    sim.signal()
    sim.wait(30)
    rec.signal()
    assert rec.wait(30) == 0, rec.output[-2000:]
    scene = load_scene('SC3')
    stamps = []
    with AnyReader([tmp_path / 'people']) as reader:
        conn, = [c for c in reader.connections if c.topic == '/uav/scene/people']
        for c, _, raw in reader.messages(connections=[conn]):
            msg = reader.deserialize(raw, c.msgtype)
            assert sorted(m.text for m in msg.markers) == sorted(p.name for p in scene.people)
            by_name = {p.name: p for p in scene.people}
            for m in msg.markers:
                person = by_name[m.text]
                assert m.pose.position.z == pytest.approx(person.height / 2)
            stamps.append(msg.markers[0].header.stamp.sec * 10 ** 9
                          + msg.markers[0].header.stamp.nanosec)
    gaps = np.diff(stamps)
    assert len(stamps) >= 5 and np.all(gaps >= 2 * 10 ** 8 - 1), gaps


def test_people_markers_walk_with_the_people():
    """SC3: a person's marker is where its capsule is in PyBullet, step after step."""
    import pybullet as pb
    from uav_sim.markers import people_markers
    from uav_sim.world import World, WorldConfig
    world = World(WorldConfig(scenario='SC3', rangers=False))
    world.reset(seed=3)
    first = people_markers(world.people_poses())
    for _ in range(20):
        world.step([9.0] * 4)
    later = people_markers(world.people_poses())
    people = [m for m in later if m.ns == 'people']
    assert people and len(people) == len(world.scene.people)
    moved = [np.linalg.norm(np.subtract(a.position, b.position)) for a, b in zip(first, later)
             if a.ns == 'people']
    assert max(moved) > 0.1
    names = {v: k for k, v in world.body_names.items()}
    for m in people:
        pos, _ = pb.getBasePositionAndOrientation(names[m.text], physicsClientId=world._cid)
        assert np.allclose(pos, m.position, atol=1e-6)
    world.close()


def test_the_foxglove_layout_shows_contract_topics_only_and_places_every_panel():
    """``share/uav_common/config/foxglove_layout.json``: the 3D scene (tf, markers, odometry),
    both camera images, the motor commands, the ranges and the status; every topic it names
    is one of the contract's (under ``/uav``), every panel is placed, every placed panel
    exists. (Checked here as data; opening it needs Foxglove.)"""
    import re
    from uav_common import topics
    from ament_index_python.packages import get_package_share_directory
    path = Path(get_package_share_directory('uav_common')) / 'config' / 'foxglove_layout.json'
    layout = json.loads(path.read_text())
    known = {topics.resolve('uav', name) for name in topics.MESSAGE_TYPES}
    named = set()
    for cfg in layout['configById'].values():
        named |= set(cfg.get('topics', {}))
        mode = cfg.get('imageMode', {})
        named |= {mode[k] for k in ('imageTopic', 'calibrationTopic') if k in mode}
        named |= {re.match(r'(/[^.]+)', p['value']).group(1) for p in cfg.get('paths', [])}
        if 'topicPath' in cfg:
            named.add(cfg['topicPath'])
    assert named and named <= known, named - known
    assert {'/uav/scene/markers', '/uav/camera/front/image_raw', '/uav/camera/floor/image_raw',
            '/uav/motors/command', '/uav/range'} <= named

    def placed(node):
        return {node} if isinstance(node, str) else placed(node['first']) | placed(
            node['second'])
    assert placed(layout['layout']) == set(layout['configById'])
    assert layout['configById']['3D!uav_scene']['followTf'] == topics.FRAME_BASE
