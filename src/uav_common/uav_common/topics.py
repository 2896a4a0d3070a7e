"""Topic, service and frame names of the uav_rl topic contract (README, "Topic contract").

The one home of every name: publishers and subscribers import these constants; no literal topic
strings elsewhere. Names are relative (no leading ``/``) so they resolve under the vehicle
namespace (default :data:`DEFAULT_NAMESPACE`), except ``/clock``, which is global.
Pure Python: importing this module never imports rclpy.
"""

DEFAULT_NAMESPACE = 'uav'

CLOCK = '/clock'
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

SRV_RESET = 'sim/reset'

FRAME_WORLD = 'world'
FRAME_BASE = 'base_link'
FRAME_CAMERA_FRONT = 'camera_front'
FRAME_CAMERA_FLOOR = 'camera_floor'

#: Topics that carry one message per lock-step control step, all with the step's stamp.
STEP_TOPICS = (ODOM, POSE, IMU, RANGE, STATUS, TARGET)
#: Camera topics, published only when images are enabled.
CAMERA_TOPICS = (CAMERA_FRONT_IMAGE, CAMERA_FRONT_INFO, CAMERA_FLOOR_IMAGE, CAMERA_FLOOR_INFO)


def resolve(namespace: str, name: str) -> str:
    """Return the absolute name of ``name`` under ``namespace`` ('uav', 'odom' -> /uav/odom).

    Absolute names (leading ``/``) are returned unchanged.
    """
    if name.startswith('/'):
        return name
    ns = namespace.strip('/')
    return f'/{ns}/{name}' if ns else f'/{name}'
