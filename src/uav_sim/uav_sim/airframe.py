"""Airframes: the physical constants of a quadrotor, one YAML file each, as a frozen dataclass.

Files live in ``uav_sim/data/airframes/<name>.yaml``. Motor order (``uav_msgs/MotorCommand``),
base_link FLU (REP 103), seen from above: 1 front-left (+x, +y), 2 front-right (+x, -y),
3 rear-right (-x, -y), 4 rear-left (-x, +y); rotors sit on the diagonals at ``arm_length``.
Pure Python (numpy, yaml), no rclpy.
"""
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np
import yaml

AIRFRAME_DIR = Path(__file__).resolve().parent / 'data' / 'airframes'
GRAVITY = 9.81
"""Gravitational acceleration [m/s^2] (the value the thesis' simulator uses)."""
PWM_MIN = 0.0
PWM_MAX = 100.0

#: unit vectors of the rotor positions in motor order 1 FL, 2 FR, 3 RR, 4 RL (base_link FLU)
_ROTOR_DIRECTIONS = np.array([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0],
                              [-1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]]) / math.sqrt(2.0)


class AirframeError(ValueError):
    """An airframe file that cannot be used; the message names file, key and value."""


@dataclass(frozen=True)
class Airframe:
    """Physical constants of one quadrotor (all SI, base_link FLU)."""

    name: str
    """Airframe name (file stem)."""
    mass: float
    """Total mass [kg]."""
    inertia: tuple
    """Principal moments of inertia (Ixx, Iyy, Izz) [kg m^2], (3,)."""
    arm_length: float
    """Distance from the centre of mass to each rotor axis [m]."""
    rotor_positions: np.ndarray
    """Rotor positions [m, base_link FLU], (4, 3) float64, motor order 1 FL, 2 FR, 3 RR, 4 RL."""
    thrust_coeffs: tuple
    """(a2, a1, a0): thrust per rotor T = a2 pwm^2 + a1 pwm + a0 [N] (thesis eq. 4.1)."""
    yaw_torque_coeff: float
    """Reaction torque per rotor per PWM unit [N m / pwm]."""
    yaw_signs: tuple
    """Sign of each rotor's reaction torque about +z, motor order, (4,) of +-1."""
    motor_time_constant: float
    """First-order motor lag time constant [s] (0 = none); used only when lag is enabled."""
    hull_half_extents: tuple
    """Half extents of the collision box (x, y, z) [m, base_link FLU], (3,)."""
    source: str = ''
    """File the airframe was read from."""

    def thrust(self, pwm):
        """Thrust per rotor [N] for PWM [%] (scalar or array, vectorised, float64)."""
        a2, a1, a0 = self.thrust_coeffs
        pwm = np.asarray(pwm, dtype=np.float64)
        return (a2 * pwm + a1) * pwm + a0

    def hover_pwm(self):
        """PWM [%] at which four rotors carry the weight (positive root of eq. 4.1 = m g / 4)."""
        a2, a1, a0 = self.thrust_coeffs
        c = a0 - self.mass * GRAVITY / 4.0
        if a2 == 0.0:
            return float(-c / a1)
        return float((-a1 + math.sqrt(a1 * a1 - 4.0 * a2 * c)) / (2.0 * a2))

    def yaw_torques(self, pwm):
        """Reaction torque of each rotor about +z [N m], (4,) float64, for PWM [%] (4,)."""
        return self.yaw_torque_coeff * np.asarray(self.yaw_signs, dtype=np.float64) * pwm


def _number(data, key, source, positive=True, allow_zero=False):
    if key not in data:
        raise AirframeError(f'{source}: missing key {key!r}')
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise AirframeError(f'{source}: {key}={value!r} is not a finite number')
    if positive and (value < 0 or (value == 0 and not allow_zero)):
        raise AirframeError(f'{source}: {key}={value!r} must be > 0')
    return float(value)


def _vector(data, key, source, n):
    value = data.get(key)
    if (not isinstance(value, (list, tuple)) or len(value) != n
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in value)):
        raise AirframeError(f'{source}: {key}={value!r} must be a list of {n} finite numbers')
    return tuple(float(v) for v in value)


def parse_airframe(data, source='<dict>'):
    """Build an :class:`Airframe` from a parsed YAML mapping; raises :class:`AirframeError`."""
    if not isinstance(data, dict):
        raise AirframeError(f'{source}: top level must be a mapping, got {type(data).__name__}')
    known = {'name', 'mass', 'inertia', 'arm_length', 'thrust_coeffs', 'yaw_torque_coeff',
             'yaw_signs', 'motor_time_constant', 'hull_half_extents'}
    unknown = sorted(set(data) - known)
    if unknown:
        raise AirframeError(f'{source}: unknown keys {unknown}')
    inertia = _vector(data, 'inertia', source, 3)
    if min(inertia) <= 0:
        raise AirframeError(f'{source}: inertia={list(inertia)} must be > 0')
    signs = _vector(data, 'yaw_signs', source, 4)
    if any(s not in (-1.0, 1.0) for s in signs) or sum(signs) != 0:
        raise AirframeError(f'{source}: yaw_signs={list(signs)} must be +-1, two of each')
    arm = _number(data, 'arm_length', source)
    hull = _vector(data, 'hull_half_extents', source, 3)
    if min(hull) <= 0:
        raise AirframeError(f'{source}: hull_half_extents={list(hull)} must be > 0')
    frame = Airframe(
        name=str(data.get('name', Path(source).stem)),
        mass=_number(data, 'mass', source),
        inertia=inertia,
        arm_length=arm,
        rotor_positions=_ROTOR_DIRECTIONS * arm,
        thrust_coeffs=_vector(data, 'thrust_coeffs', source, 3),
        yaw_torque_coeff=_number(data, 'yaw_torque_coeff', source, allow_zero=True),
        yaw_signs=tuple(int(s) for s in signs),
        motor_time_constant=_number(data, 'motor_time_constant', source, allow_zero=True),
        hull_half_extents=hull,
        source=str(source),
    )
    frame.rotor_positions.setflags(write=False)
    if frame.thrust(PWM_MAX) * 4 <= frame.mass * GRAVITY:
        raise AirframeError(f'{source}: 4 x thrust(100)={4 * frame.thrust(PWM_MAX):.3f} N cannot '
                            f'lift mass {frame.mass} kg')
    return frame


def load_airframe(name_or_path):
    """Load a packaged airframe by name (``'thesis'``, ``'ardrone2'``) or a YAML file by path."""
    path = Path(name_or_path)
    if path.suffix not in ('.yaml', '.yml'):
        path = AIRFRAME_DIR / f'{name_or_path}.yaml'
    if not path.is_file():
        known = sorted(p.stem for p in AIRFRAME_DIR.glob('*.yaml'))
        raise AirframeError(f'unknown airframe {str(name_or_path)!r} (no file {path}); '
                            f'packaged: {known}')
    with open(path, encoding='utf-8') as stream:
        try:
            data = yaml.safe_load(stream)
        except yaml.YAMLError as exc:
            raise AirframeError(f'{path}: invalid YAML: {exc}') from exc
    return parse_airframe(data, str(path))


def available_airframes():
    """Names of the packaged airframes."""
    return sorted(p.stem for p in AIRFRAME_DIR.glob('*.yaml'))
