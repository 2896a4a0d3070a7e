"""The vehicle's static frames for ``/tf_static`` (pure numpy).

``base_link`` -> each of the ten rangers' frames (``topics.RANGER_FRAMES``, the frame_ids
of uav_msgs/RangeArray; origin where its beam leaves the hull, x along the beam: the
sensor_msgs/Range convention) and ``base_link`` -> the two camera frames, which are
**optical** (z along the view, x right in the image, y down: REP 103's camera convention; the
images and camera_info carry these frame ids). The dynamic ``world`` ->
``base_link`` comes with every step (the odometry pose).
"""
import numpy as np

from uav_common import topics
from uav_common.convert import matrix_to_quat
from uav_sim.sensors import camera_mounts, ranger_axes, ranger_origins


def _frame_with_x(axis):
    """Rotation [base_link] whose x column is ``axis`` (unit), (3, 3), right-handed."""
    x = np.asarray(axis, dtype=np.float64)
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def optical_rotation(forward, up):
    """Rotation [base_link] of an optical frame looking along ``forward`` with ``up``, (3, 3)."""
    z = np.asarray(forward, dtype=np.float64)
    y = -np.asarray(up, dtype=np.float64)
    return np.column_stack([np.cross(y, z), y, z])


def static_transforms(hull_half_extents):
    """``[(child frame, translation (3,) [m], quaternion xyzw (4,))]``, parent ``base_link``."""
    out = []
    for i, (origin, axis) in enumerate(zip(ranger_origins(hull_half_extents), ranger_axes())):
        out.append((topics.RANGER_FRAMES[i], origin, matrix_to_quat(_frame_with_x(axis))))
    mounts = camera_mounts(hull_half_extents)
    for frame, key in ((topics.FRAME_CAMERA_FRONT, 'front'),
                       (topics.FRAME_CAMERA_FLOOR, 'floor')):
        offset, forward, up = mounts[key]
        out.append((frame, np.asarray(offset, dtype=np.float64),
                    matrix_to_quat(optical_rotation(forward, up))))
    return out
