"""Camera images from MCAP bags (as the recorder writes them) -> an :class:`ImageSet`.

Reads ``sensor_msgs/msg/Image`` on ``<ns>/camera/front/image_raw`` and
``<ns>/camera/floor/image_raw`` (names from :mod:`uav_common.topics`), pairs front and floor by
``header.stamp`` and labels each pair with the ``<ns>/pose`` of the same stamp when the bag has
it. Files are read with :mod:`uav_bag` (which also reads a file cut short by a crash)
and decoded from the schemas stored in the file (``decode='dynamic'``), so no rclpy is imported.
"""
import numpy as np

from uav_common import topics
from uav_encoder.dataset import ImageSet

_FRONT = topics.CAMERA_FRONT_IMAGE
_FLOOR = topics.CAMERA_FLOOR_IMAGE
_POSE = topics.POSE


class BagImageError(ValueError):
    """A bag that gives no usable images; the message names the file and topic."""


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def image_to_rgb8(msg, where: str) -> np.ndarray:
    """Convert a decoded sensor_msgs/Image (rgb8, bgr8, mono8) to (H, W, 3) uint8 rgb."""
    h, w, step, enc = int(msg.height), int(msg.width), int(msg.step), str(msg.encoding)
    channels = {'rgb8': 3, 'bgr8': 3, 'mono8': 1}.get(enc)
    if channels is None:
        raise BagImageError(f'{where}: image encoding {enc!r} not supported (rgb8, bgr8, mono8)')
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if step < w * channels or len(data) < step * h:
        raise BagImageError(f'{where}: image {w}x{h} {enc} step {step} does not fit '
                            f'{len(data)} bytes')
    img = data[:step * h].reshape(h, step)[:, :w * channels].reshape(h, w, channels)
    if enc == 'bgr8':
        img = img[:, :, ::-1]
    elif enc == 'mono8':
        img = np.repeat(img, 3, axis=2)
    return np.ascontiguousarray(img)


def _match(topic: str, relative: str, namespace):
    if namespace is None:
        return topic.endswith('/' + relative) or topic == relative
    return topic == topics.resolve(namespace, relative)


def load_bag_images(paths, namespace=None) -> ImageSet:
    """Pairs of camera images from the bags at ``paths`` (``.mcap`` files or bag directories).

    ``namespace`` selects the vehicle (e.g. ``'uav'``); None takes any namespace but refuses
    bags that hold cameras of more than one. Unpaired images are skipped (and counted in the
    metadata).
    """
    from uav_bag import bag_info, BagError, read_messages

    paths = [str(p) for p in ([paths] if isinstance(paths, str) else paths)]
    fronts, floors, poses, names, files = {}, {}, {}, set(), []
    for path in paths:
        try:
            info = bag_info(path)
            files += list(info.files)
            wanted = {}
            for topic in info.topics:
                for rel, kind in ((_FRONT, 'front'), (_FLOOR, 'floor'), (_POSE, 'pose')):
                    if _match(topic, rel, namespace):
                        wanted[topic] = kind
                        if kind != 'pose':
                            names.add(topic[:-len(rel)])
            if not wanted:
                continue
            for topic, msg, _ in read_messages(path, topics=sorted(wanted), decode='dynamic'):
                kind = wanted[topic]
                if kind == 'pose':
                    p = msg.pose
                    poses[_stamp_ns(msg)] = (
                        (p.position.x, p.position.y, p.position.z),
                        (p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w))
                else:
                    (fronts if kind == 'front' else floors)[_stamp_ns(msg)] = image_to_rgb8(
                        msg, f'{path} {topic}')
        except BagError as exc:
            raise BagImageError(f'bag {path}: {exc}') from exc
    if len(names) > 1:
        raise BagImageError(f'bags {paths}: cameras of several namespaces {sorted(names)}; '
                            f'pass namespace=')
    stamps = sorted(set(fronts) & set(floors))
    if not stamps:
        raise BagImageError(f'bags {paths}: no front/floor image pair with equal stamps on '
                            f'*{_FRONT} and *{_FLOOR} ({len(fronts)} front, {len(floors)} '
                            f'floor images)')
    sizes = {fronts[s].shape for s in stamps} | {floors[s].shape for s in stamps}
    if len(sizes) > 1:
        raise BagImageError(f'bags {paths}: camera images of several sizes {sorted(sizes)}')
    nan_pose = ((np.nan,) * 3, (0.0, 0.0, 0.0, 1.0))
    n = len(stamps)
    return ImageSet(
        front=np.stack([fronts[s] for s in stamps]), floor=np.stack([floors[s] for s in stamps]),
        scenario=np.array([''] * n),
        position=np.array([poses.get(s, nan_pose)[0] for s in stamps], dtype=np.float64),
        orientation=np.array([poses.get(s, nan_pose)[1] for s in stamps], dtype=np.float64),
        stamp_ns=np.array(stamps, dtype=np.int64), episode=np.zeros(n, dtype=np.int64),
        metadata={'source': 'bag', 'files': files, 'unpaired_front': len(fronts) - n,
                  'unpaired_floor': len(floors) - n})
