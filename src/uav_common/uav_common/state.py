"""What one control step of the contract carries, as plain numpy: :class:`StepState`.

The sim core produces it, the sim node publishes it (one message per topic, one stamp), the agent
node rebuilds it from those messages, and the agent core consumes it. Because both the
in-process path and the ROS graph go through this one type, they give the same transitions.

dtypes follow the messages so that a message round trip is exact: float64 where the message
field is float64 (odometry, pose, imu, points), float32 where it is float32 (ranges, PWM,
codes). Frames: ``world`` is ENU, ``base_link`` is FLU (REP 103). Pure Python, no rclpy.
"""
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

RANGE_COUNT = 10
MOTOR_COUNT = 4


def _zeros(n, dtype=np.float64):
    return np.zeros(n, dtype=dtype)


@dataclass
class StepState:
    """All contract data of one control step (the observation the agent answers)."""

    stamp_ns: int = 0
    """Sim time of the step [ns]; the header.stamp of every message of the step."""
    episode_id: int = 0
    """Episode counter of the sim (first episode 1)."""
    step: int = 0
    """Control steps since reset (0 = first observation)."""
    position: np.ndarray = field(default_factory=lambda: _zeros(3))
    """Vehicle position [m, world ENU], (3,) float64."""
    orientation: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    """Attitude quaternion (x, y, z, w), base_link -> world, (4,) float64."""
    linear_velocity: np.ndarray = field(default_factory=lambda: _zeros(3))
    """Linear velocity [m/s, base_link FLU] (odometry twist convention), (3,) float64."""
    angular_velocity: np.ndarray = field(default_factory=lambda: _zeros(3))
    """Body rates [rad/s, base_link FLU], (3,) float64."""
    linear_acceleration: np.ndarray = field(default_factory=lambda: _zeros(3))
    """IMU specific force [m/s^2, base_link FLU] (reads +9.81 z at rest), (3,) float64."""
    ranges: np.ndarray = field(default_factory=lambda: np.full(RANGE_COUNT, np.inf,
                                                               dtype=np.float32))
    """Ultrasonic ranges [m], (10,) float32, +inf = nothing within max range; index order of
    uav_msgs/RangeArray (0 top, 1 bottom, 2..9 around at 0, 45, ..., 315 deg)."""
    target: np.ndarray = field(default_factory=lambda: _zeros(3))
    """Target position of the episode [m, world ENU], (3,) float64."""
    collision: bool = False
    """The vehicle touches another body this step."""
    collision_with: str = ''
    """Name of the body hit, '' if none."""
    inside_arena: bool = True
    """Inside the arena's flight limit."""
    distance_to_target: float = 0.0
    """Euclidean distance to target [m] (float32 in the message)."""
    scenario: str = 'SC0'
    """Scenario name."""
    clipped_commands: int = 0
    """PWM values clipped to [0, 100] since the sim started."""
    last_command: np.ndarray = field(default_factory=lambda: _zeros(MOTOR_COUNT, np.float32))
    """PWM applied during the period that led to this step [%], (4,) float32 (agent-side)."""
    image_front: Optional[np.ndarray] = None
    """Front camera rgb8 (64, 64, 3) uint8, or None when cameras are off."""
    image_floor: Optional[np.ndarray] = None
    """Floor camera rgb8 (64, 64, 3) uint8, or None when cameras are off."""
    code_front: Optional[np.ndarray] = None
    """Encoder code of the front image, (h*w,) float32, or None."""
    code_floor: Optional[np.ndarray] = None
    """Encoder code of the floor image, (h*w,) float32, or None."""
    code_loss: float = 0.0
    """Mean reconstruction loss of the two images (float32 in the message)."""

    def copy(self):
        """Return a deep copy: every array field copied."""
        out = StepState(**self.__dict__)
        for key, value in self.__dict__.items():
            if isinstance(value, np.ndarray):
                setattr(out, key, value.copy())
        return out
