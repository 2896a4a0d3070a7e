"""Offline training data from MCAP bags written by the project's bag writer (real files)."""
import numpy as np
import pytest

import uav_bag as bag
from uav_common import topics
from uav_encoder import cli
from uav_encoder.bagio import BagImageError, load_bag_images
from uav_encoder.checkpoint import load_checkpoint
from uav_encoder.synthetic import synthetic_pair


def _write_bag(directory, n, namespace='uav', skip_floor_at=None):
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    writer = bag.BagWriter(str(directory), 'run')
    handles = {
        'front': writer.add_topic(topics.resolve(namespace, topics.CAMERA_FRONT_IMAGE),
                                  'sensor_msgs/msg/Image'),
        'floor': writer.add_topic(topics.resolve(namespace, topics.CAMERA_FLOOR_IMAGE),
                                  'sensor_msgs/msg/Image'),
        'pose': writer.add_topic(topics.resolve(namespace, topics.POSE),
                                 'geometry_msgs/msg/PoseStamped'),
    }
    rng = np.random.default_rng(0)
    pairs = []
    for i in range(n):
        t = 1_000_000_000 + i * 50_000_000
        front, floor = synthetic_pair(rng)
        pairs.append((t, front, floor))
        for key, img in (('front', front), ('floor', floor)):
            if key == 'floor' and i == skip_floor_at:
                continue
            msg = Image(height=64, width=64, encoding='rgb8', step=64 * 3,
                        data=img.tobytes())
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
            writer.write(handles[key], serialize_message(msg), t)
        pose = PoseStamped()
        pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(t, 1_000_000_000)
        pose.pose.position.x = float(i)
        writer.write(handles['pose'], serialize_message(pose), t)
    writer.close()
    return pairs


def test_bag_images_pair_by_stamp_with_pose_labels(tmp_path):
    pairs = _write_bag(tmp_path / 'b', 6, skip_floor_at=2)
    images = load_bag_images([tmp_path / 'b'])
    assert len(images) == 5  # stamp of index 2 has no floor image
    assert images.metadata['unpaired_front'] == 1
    kept = [p for i, p in enumerate(pairs) if i != 2]
    assert np.array_equal(images.stamp_ns, [p[0] for p in kept])
    assert np.array_equal(images.front, np.stack([p[1] for p in kept]))
    assert np.array_equal(images.floor, np.stack([p[2] for p in kept]))
    assert np.array_equal(images.position[:, 0], [0, 1, 3, 4, 5])


def test_bag_errors_name_the_problem(tmp_path):
    _write_bag(tmp_path / 'b', 2)
    with pytest.raises(BagImageError, match='no front/floor image pair'):
        load_bag_images([tmp_path / 'b'], namespace='other')
    with pytest.raises(BagImageError, match='nothing_here'):
        load_bag_images([tmp_path / 'nothing_here'])


def test_train_cli_from_bag(tmp_path, capsys):
    _write_bag(tmp_path / 'b', 8)
    ckpt = tmp_path / 'enc.pt'
    rc = cli.train_main(['--bag', str(tmp_path / 'b'), '--out', str(ckpt), '--epochs', '1'])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert '8 pairs: 6 train, 2 validation' in out
    _, meta = load_checkpoint(ckpt)
    assert meta['training']['data'] == [str(tmp_path / 'b')]
