"""Topic, service and frame names of the uav_rl topic contract (README, "Topic contract").

The one home of every name: publishers and subscribers import these constants; no literal topic
strings elsewhere. Names are relative (no leading ``/``) so they resolve under the vehicle
namespace (default :data:`DEFAULT_NAMESPACE`), except ``/clock``, ``/tf`` and ``/tf_static``,
which are global as in every ROS graph.
Pure Python: importing this module never imports rclpy.
"""

DEFAULT_NAMESPACE = 'uav'

CLOCK = '/clock'
TF = '/tf'
TF_STATIC = '/tf_static'
MOTOR_COMMAND = 'motors/command'
ODOM = 'odom'
POSE = 'pose'
IMU = 'imu'
RANGE = 'range'
CAMERA_FRONT_IMAGE = 'camera/front/image_raw'
CAMERA_FRONT_INFO = 'camera/front/camera_info'
CAMERA_FLOOR_IMAGE = 'camera/floor/image_raw'
CAMERA_FLOOR_INFO = 'camera/floor/camera_info'
STATUS = 'status'
TARGET = 'target'
ENCODER_CODES = 'encoder/codes'
AGENT_EPISODE = 'agent/episode'
SCENE_MARKERS = 'scene/markers'
SCENE_PEOPLE = 'scene/people'

SRV_RESET = 'sim/reset'

FRAME_WORLD = 'world'
FRAME_BASE = 'base_link'
FRAME_CAMERA_FRONT = 'camera_front'
FRAME_CAMERA_FLOOR = 'camera_floor'
RANGER_FRAMES = ('range_top', 'range_bottom') + tuple(f'range_around_{k * 45:03d}'
                                                      for k in range(8))
"""frame_id of each sensor_msgs/Range in uav_msgs/RangeArray, index order (0 top, 1 bottom,
2.. around at 0, 45, ..., 315 deg); in ``/tf_static`` each has x along its beam. The camera
frames are optical (z forward, x right, y down)."""

#: Topics that carry one message per lock-step control step, all with the step's stamp.
STEP_TOPICS = (ODOM, POSE, IMU, RANGE, STATUS, TARGET)
#: Camera topics, published only when images are enabled.
CAMERA_TOPICS = (CAMERA_FRONT_IMAGE, CAMERA_FRONT_INFO, CAMERA_FLOOR_IMAGE, CAMERA_FLOOR_INFO)

#: Topic -> ROS type name of every topic of the contract (the one home of this map).
MESSAGE_TYPES = {
    CLOCK: 'rosgraph_msgs/msg/Clock', MOTOR_COMMAND: 'uav_msgs/msg/MotorCommand',
    ODOM: 'nav_msgs/msg/Odometry', POSE: 'geometry_msgs/msg/PoseStamped',
    IMU: 'sensor_msgs/msg/Imu', RANGE: 'uav_msgs/msg/RangeArray',
    CAMERA_FRONT_IMAGE: 'sensor_msgs/msg/Image', CAMERA_FLOOR_IMAGE: 'sensor_msgs/msg/Image',
    CAMERA_FRONT_INFO: 'sensor_msgs/msg/CameraInfo',
    CAMERA_FLOOR_INFO: 'sensor_msgs/msg/CameraInfo',
    STATUS: 'uav_msgs/msg/VehicleStatus', TARGET: 'geometry_msgs/msg/PointStamped',
    ENCODER_CODES: 'uav_msgs/msg/ImageCodes', AGENT_EPISODE: 'uav_msgs/msg/EpisodeReport',
    TF: 'tf2_msgs/msg/TFMessage', TF_STATIC: 'tf2_msgs/msg/TFMessage',
    SCENE_MARKERS: 'visualization_msgs/msg/MarkerArray',
    SCENE_PEOPLE: 'visualization_msgs/msg/MarkerArray',
}


def message_class(name: str):
    """Return the message class of topic ``name`` (imports its message package, not rclpy)."""
    import importlib
    package, _, kind = MESSAGE_TYPES[name].split('/')
    return getattr(importlib.import_module(f'{package}.msg'), kind)


def resolve(namespace: str, name: str) -> str:
    """Return the absolute name of ``name`` under ``namespace`` ('uav', 'odom' -> /uav/odom).

    Absolute names (leading ``/``) are returned unchanged.
    """
    if name.startswith('/'):
        return name
    ns = namespace.strip('/')
    return f'/{ns}/{name}' if ns else f'/{name}'


GLOBAL_TOPICS = (CLOCK, TF, TF_STATIC)
"""The contract's global topics. In a fleet graph (several vehicles, one per namespace) each
vehicle's nodes have them remapped under the vehicle's namespace (``/uav1/clock``, ...): every
sim keeps its own sim time and its own ``world -> base_link`` (:func:`fleet_remaps`)."""


def fleet_namespaces(vehicles: int):
    """Namespaces of a run with ``vehicles`` vehicles: ``uav`` for one, ``uav0``.. for more."""
    n = int(vehicles)
    if n < 1:
        raise ValueError(f'vehicles:={n}: at least one vehicle')
    return [DEFAULT_NAMESPACE] if n == 1 else [f'{DEFAULT_NAMESPACE}{k}' for k in range(n)]


def fleet_name(namespace: str, name: str) -> str:
    """Absolute name of contract topic ``name`` of the fleet vehicle ``namespace``.

    Relative names resolve under the namespace; the global topics move under it
    (``uav1``, ``/clock`` -> ``/uav1/clock``).
    """
    return resolve(namespace, name.lstrip('/') if name in GLOBAL_TOPICS else name)


def fleet_remaps(namespace: str):
    """(from, to) remappings of a fleet vehicle's nodes: its global topics under ``namespace``."""
    return [(name, fleet_name(namespace, name)) for name in GLOBAL_TOPICS]
