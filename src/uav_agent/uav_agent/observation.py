"""Observation vector of Table 4.1 (54 values, 14 named groups) and the stage masks of Table 5.1.

The vector always has the full layout; a stage enables a set of groups and the others read
exactly zero. Order and scaling (each group scaled to O(1); the thesis and the reference code fed
raw values, e.g. PWM 0..100, which saturates tanh units):

====  =========================  ==  =============================================================
item  group                      n   content, frame, scaling
====  =========================  ==  =============================================================
1     UAV_Position_X_Y_Z          3  e = position - target [m, world ENU] * ``position_scale``;
                                     with ``position_clip`` c > 0 the vector is saturated at
                                     length c first (direction kept); with ``position_knee``
                                     k > 0 each axis is then
                                     ``position_scale * k * sign(e) * log(1 + |e| / k)``
2     UAV_Rotation_Matrix         9  R (base_link -> world), row-major, unscaled (in [-1, 1])
3     UAV_Angular_Velocity        3  body rates p, q, r [rad/s, base_link FLU] * ``rate_scale``
4     UAV_Linear_Velocity         3  velocity [m/s] in ``velocity_frame`` * ``velocity_scale``
5     UAV_Propellers_Action       4  last applied PWM in action units (PwmMap.to_action)
6     UAV_Ultrasonic_Sensors     10  proximity 1 - range / 3 m: 0 = nothing within 3 m (+inf),
                                     1 = contact (RangeArray order); ``ranger_encoding:
                                     range`` gives the earlier range / 3 m (1 = nothing)
7     UAV_Global_Limit            1  1 inside the arena's flight limit, else 0
8     UAV_Travelled_Path          1  path flown this episode [m] * ``path_scale``
9     UAV_Last_Floor_Image        4  floor-camera code of the previous step
10    UAV_Last_Front_Image        4  front-camera code of the previous step
11    UAV_Currently_Floor_Image   4  floor-camera code of this step
12    UAV_Currently_Front_Image   4  front-camera code of this step
13    UAV_Autoencoder_Loss_Rate   1  reconstruction loss * ``code_loss_scale``
14    UAV_Position_Env            3  position [m, world ENU] * ``env_position_scale``
====  =========================  ==  =============================================================

Departures: item 3 uses body rates (what an IMU measures) instead of Euler-angle rates; item 4 may
be taken in the body frame (``velocity_frame='body'``), the original used world-frame velocity.
Pure numpy, no rclpy.
"""
from dataclasses import asdict, dataclass, replace
import hashlib
import json

import numpy as np

from uav_agent.errors import AgentConfigError

#: (name, size) of every group, in Table 4.1 order.
GROUPS = (
    ('UAV_Position_X_Y_Z', 3),
    ('UAV_Rotation_Matrix', 9),
    ('UAV_Angular_Velocity', 3),
    ('UAV_Linear_Velocity', 3),
    ('UAV_Propellers_Action', 4),
    ('UAV_Ultrasonic_Sensors', 10),
    ('UAV_Global_Limit', 1),
    ('UAV_Travelled_Path', 1),
    ('UAV_Last_Floor_Image', 4),
    ('UAV_Last_Front_Image', 4),
    ('UAV_Currently_Floor_Image', 4),
    ('UAV_Currently_Front_Image', 4),
    ('UAV_Autoencoder_Loss_Rate', 1),
    ('UAV_Position_Env', 3),
)
OBS_DIM = sum(n for _, n in GROUPS)
assert OBS_DIM == 54

#: slice of each group in the vector
SLICES = {}
_start = 0
for _name, _n in GROUPS:
    SLICES[_name] = slice(_start, _start + _n)
    _start += _n

_BASE = ('UAV_Position_X_Y_Z', 'UAV_Rotation_Matrix', 'UAV_Angular_Velocity',
         'UAV_Linear_Velocity', 'UAV_Propellers_Action')
_IMAGES = ('UAV_Last_Floor_Image', 'UAV_Last_Front_Image', 'UAV_Currently_Floor_Image',
           'UAV_Currently_Front_Image', 'UAV_Autoencoder_Loss_Rate')
#: enabled groups per stage (Table 5.1: Empty, Free, Obstacle, Dynamic scenario)
STAGES = {
    'SC0': _BASE,
    'SC1': _BASE + ('UAV_Ultrasonic_Sensors', 'UAV_Global_Limit', 'UAV_Position_Env'),
    'SC2': tuple(name for name, _ in GROUPS),
    'SC3': _BASE + ('UAV_Ultrasonic_Sensors', 'UAV_Global_Limit', 'UAV_Travelled_Path',
                    'UAV_Position_Env'),
}
#: columns of the eight horizontal rangers (range_around_000..315, after top and bottom)
AROUND_RANGERS = tuple(range(SLICES['UAV_Ultrasonic_Sensors'].start + 2,
                             SLICES['UAV_Ultrasonic_Sensors'].stop))
#: groups that need camera images (and the encoder)
IMAGE_GROUPS = frozenset(_IMAGES)


def observation_bounds():
    """Return (low, high) of the observation, (54,) float32 each.

    Exact where the builder bounds a group (rotation matrix [-1, 1], rangers and the global
    limit [0, 1]), the float32 range elsewhere.
    """
    big = np.finfo(np.float32).max
    low = np.full(OBS_DIM, -big, dtype=np.float32)
    high = np.full(OBS_DIM, big, dtype=np.float32)
    low[SLICES['UAV_Rotation_Matrix']], high[SLICES['UAV_Rotation_Matrix']] = -1.0, 1.0
    for name in ('UAV_Ultrasonic_Sensors', 'UAV_Global_Limit'):
        low[SLICES[name]], high[SLICES[name]] = 0.0, 1.0
    return low, high


RANGE_MAX = 3.0
LAYOUT_VERSION = 1


@dataclass(frozen=True)
class ObservationConfig:
    """Observation assembly settings."""

    stage: str = 'SC0'
    """Stage whose groups are enabled (Table 5.1): SC0, SC1, SC2 or SC3."""
    velocity_frame: str = 'world'
    """Frame of UAV_Linear_Velocity: ``world`` (ENU, as the original) or ``body`` (FLU)."""
    position_scale: float = 1.0
    """Multiplier of the position error [1/m] (corner starts are ~2 m away); with
    ``position_knee`` > 0 it is the gain at the target."""
    position_knee: float = 0.0
    """0 = linear position error. k > 0 [m]: logarithmic per axis beyond k,
    ``position_scale * k * sign(e) * log(1 + |e| / k)``: the gain stays ``position_scale``
    near the target (fine hover) while far errors grow slowly (12 m -> 2.4 at k 0.1, scale 5)."""
    position_clip: float = 0.0
    """0 = off. c > 0 [m]: the position error vector is saturated at length c (its direction
    kept) before scaling, so a start 12 m away reads like one c away (SC1-SC3 starts are up to
    ~12 m from the target; SC0's corners ~2.2 m, so a clip above that leaves SC0 unchanged)."""
    ranger_encoding: str = 'proximity'
    """``proximity``: 1 - range / 3 m, so nothing in range (and a disabled group) reads 0 and
    switching the rangers on is function-preserving. ``range``: range / 3 m (1 = nothing),
    the earlier encoding."""
    rate_scale: float = 0.25
    """Multiplier of body rates [s/rad]."""
    velocity_scale: float = 0.5
    """Multiplier of linear velocity [s/m]."""
    path_scale: float = 0.1
    """Multiplier of the travelled path [1/m]."""
    code_loss_scale: float = 10.0
    """Multiplier of the autoencoder reconstruction loss (MSE of [0, 1] images)."""
    env_position_scale: float = 0.2
    """Multiplier of the absolute position [1/m]."""

    def __post_init__(self):
        """Validate stage and frame."""
        if self.stage not in STAGES:
            raise AgentConfigError(f'observation.stage: unknown stage {self.stage!r}; '
                                   f'expected one of {sorted(STAGES)}')
        if self.position_knee < 0:
            raise AgentConfigError(f'observation.position_knee must be >= 0, got '
                                   f'{self.position_knee}')
        if self.position_clip < 0:
            raise AgentConfigError(f'observation.position_clip must be >= 0, got '
                                   f'{self.position_clip}')
        if self.ranger_encoding not in ('proximity', 'range'):
            raise AgentConfigError(f'observation.ranger_encoding: {self.ranger_encoding!r} is '
                                   "not 'proximity' or 'range'")
        if self.velocity_frame not in ('world', 'body'):
            raise AgentConfigError(f'observation.velocity_frame: {self.velocity_frame!r} is '
                                   "not 'world' or 'body'")


#: option -> value that leaves the layout id as it was before the option existed
_NEUTRAL = {'position_knee': 0.0, 'position_clip': 0.0, 'ranger_encoding': 'proximity'}


def stage_mask(stage):
    """Boolean mask (54,) of the values a stage enables."""
    if stage not in STAGES:
        raise AgentConfigError(f'unknown stage {stage!r}; expected one of {sorted(STAGES)}')
    mask = np.zeros(OBS_DIM, dtype=bool)
    for name in STAGES[stage]:
        mask[SLICES[name]] = True
    return mask


#: short names of the sensor groups an ablation zeroes (``evaluate --zero``)
GROUP_ALIASES = {'rangers': ('UAV_Ultrasonic_Sensors',), 'codes': _IMAGES}


def zero_mask(names):
    """Boolean mask (54,) of the groups named (Table 4.1 names or :data:`GROUP_ALIASES`).

    Raises AgentConfigError naming an unknown group and the valid names.
    """
    mask = np.zeros(OBS_DIM, dtype=bool)
    for name in names:
        groups = GROUP_ALIASES.get(name, (name,) if name in SLICES else None)
        if groups is None:
            raise AgentConfigError(f'unknown observation group {name!r}; expected one of '
                                   f'{sorted(GROUP_ALIASES)} or {[g for g, _ in GROUPS]}')
        for g in groups:
            mask[SLICES[g]] = True
    return mask


def needs_images(stage):
    """Tell whether the stage enables a camera-code group (the encoder must run)."""
    return any(name in IMAGE_GROUPS for name in STAGES[stage])


def layout_id(config: ObservationConfig):
    """Return the id of layout and scaling (not the stage): checkpoints must match it.

    The stage is left out on purpose: a curriculum moves a policy to the next stage. Options
    at their neutral value are left out too, so the id of a layout stays what checkpoints
    written before the option existed stored (the proximity encoding of the rangers is the
    neutral one: no checkpoint before it had the rangers enabled).
    """
    desc = {'version': LAYOUT_VERSION, 'groups': [list(g) for g in GROUPS]}
    desc.update({k: v for k, v in asdict(config).items() if k != 'stage'})
    for key, neutral in _NEUTRAL.items():
        if desc[key] == neutral:
            del desc[key]
    text = json.dumps(desc, sort_keys=True)
    return f'table4.1-v{LAYOUT_VERSION}-' + hashlib.sha256(text.encode()).hexdigest()[:12]


def scaling_id(config: ObservationConfig):
    """Return :func:`layout_id` with ``position_clip`` left out.

    Two configs with the same scaling id read the same values within the clip: an actor may
    move from one to the other (a next stage adding a clip, ``checkpoint.replace_actor``
    storing another one).
    """
    return layout_id(replace(config, position_clip=0.0))


def rotation_matrix(quat_xyzw):
    """Rotation matrix (3, 3) float64, base_link -> world, of a unit quaternion (x, y, z, w)."""
    x, y, z, w = quat_xyzw
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0 else 0.0
    return np.array([
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)]])


class ObservationBuilder:
    """Turns a :class:`uav_common.state.StepState` into the (54,) float32 vector.

    Stateful per episode (previous camera codes, travelled path): call :meth:`reset` with the
    first state of an episode, then :meth:`build` for every state (the first included).
    """

    def __init__(self, config: ObservationConfig, pwm_map):
        """``pwm_map``: the :class:`uav_agent.action.PwmMap`, inverted for item 5."""
        self.config = config
        self.mask = stage_mask(config.stage)
        self._enabled = set(STAGES[config.stage])
        self._pwm_map = pwm_map
        self._last_front = np.zeros(4, dtype=np.float32)
        self._last_floor = np.zeros(4, dtype=np.float32)
        self._cur_front = np.zeros(4, dtype=np.float32)
        self._cur_floor = np.zeros(4, dtype=np.float32)
        self._prev_position = np.zeros(3)
        self.travelled_path = 0.0
        """Path flown since reset [m]."""

    def reset(self, state):
        """Start an episode at ``state`` (clears codes and path)."""
        self._last_front[:] = 0.0
        self._last_floor[:] = 0.0
        self._cur_front[:] = 0.0
        self._cur_floor[:] = 0.0
        self._prev_position[:] = state.position
        self.travelled_path = 0.0
        self._first = True

    def build(self, state, out=None):
        """Observation of ``state``: (54,) float32; disabled groups are zero. Writes ``out``."""
        cfg = self.config
        if out is None:
            out = np.zeros(OBS_DIM, dtype=np.float32)
        else:
            out[:] = 0.0
        self.travelled_path += float(np.linalg.norm(state.position - self._prev_position))
        self._prev_position[:] = state.position
        en = self._enabled
        rot = rotation_matrix(state.orientation)
        err = state.position - state.target
        if cfg.position_clip > 0:
            norm = float(np.sqrt(err @ err))
            if norm > cfg.position_clip:
                err = err * (cfg.position_clip / norm)
        if cfg.position_knee > 0:
            k = cfg.position_knee
            err = np.sign(err) * k * np.log1p(np.abs(err) / k)
        out[0:3] = err * cfg.position_scale
        out[3:12] = rot.reshape(9)
        out[12:15] = state.angular_velocity * cfg.rate_scale
        vel = state.linear_velocity if cfg.velocity_frame == 'body' else rot @ \
            state.linear_velocity
        out[15:18] = vel * cfg.velocity_scale
        out[18:22] = self._pwm_map.to_action(state.last_command)
        if 'UAV_Ultrasonic_Sensors' in en:
            ranges = np.minimum(np.nan_to_num(state.ranges, posinf=RANGE_MAX), RANGE_MAX)
            if cfg.ranger_encoding == 'proximity':
                out[SLICES['UAV_Ultrasonic_Sensors']] = 1.0 - ranges / RANGE_MAX
            else:
                out[SLICES['UAV_Ultrasonic_Sensors']] = ranges / RANGE_MAX
        if 'UAV_Global_Limit' in en:
            out[SLICES['UAV_Global_Limit']] = 1.0 if state.inside_arena else 0.0
        if 'UAV_Travelled_Path' in en:
            out[SLICES['UAV_Travelled_Path']] = self.travelled_path * cfg.path_scale
        if en & IMAGE_GROUPS:
            if not self._first:
                self._last_front[:] = self._cur_front
                self._last_floor[:] = self._cur_floor
            if state.code_front is not None:
                self._cur_front[:] = state.code_front[:4]
            if state.code_floor is not None:
                self._cur_floor[:] = state.code_floor[:4]
            out[SLICES['UAV_Last_Floor_Image']] = self._last_floor
            out[SLICES['UAV_Last_Front_Image']] = self._last_front
            out[SLICES['UAV_Currently_Floor_Image']] = self._cur_floor
            out[SLICES['UAV_Currently_Front_Image']] = self._cur_front
            out[SLICES['UAV_Autoencoder_Loss_Rate']] = state.code_loss * cfg.code_loss_scale
        if 'UAV_Position_Env' in en:
            out[SLICES['UAV_Position_Env']] = state.position * cfg.env_position_scale
        self._first = False
        # the base groups are always written above; zero them if a stage ever disables one
        out *= self.mask
        return out
