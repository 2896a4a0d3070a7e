"""Reactive obstacle avoidance of a deployed policy: the target the actor sees steps aside.

Engineered, not learnt (the learnt part is the low-level control that flies to the target it
is shown). Each step, the ten rangers' readings less what the floor explains
(:class:`uav_agent.obstacles.RangerFloor`) give an obstacle proximity in [0, 1] per ranger:
e_k for the eight horizontal ones (d_k: a ranger's horizontal direction in the world),
e_top and e_bottom::

    push    = -sum_k e_k d_k                      (away from what is seen around)
    f       = fade(distance to the target)        (1 far, 0 within 0.3 m)
    shift   = gain * f * (push + turn * side * perp(push), e_bottom - e_top)
    aim     = clip(target - position, position_clip) * (1 - f * max_k e_k)   (brake)
    target' = position + aim + shift

``side`` (+-1) is chosen when an obstacle comes into view of the horizontal rangers, towards
the target's side of the push, and kept until none is in their view (``avoid_keep_side``;
False chooses it afresh at each step, as the teacher does: on SC2's test episodes the two
score alike). The avoidance reads the rangers as measured, also where an
ablation (``evaluate --zero rangers``) hides them from the actor.
The fade runs from ``avoid_fade`` to 0.3 m, so a target beside an obstacle is still reached.
Only what the actor sees changes: reward, metrics and the recorded target stay the true ones.
Off unless ``PolicyConfig.avoid_gain`` > 0. Training uses it only as a teacher, where
``sac.anchor_avoid_gain`` > 0: :class:`ObservationShift`, the same shift on a batch of
observations, gives the anchor's target. No rclpy.
"""
from dataclasses import replace

import numpy as np
import torch

from uav_agent.errors import AgentConfigError
from uav_agent.observation import OBS_DIM, RANGE_MAX, SLICES
from uav_agent.obstacles import ranger_floor
from uav_agent.setpoint import FADE_END_M, PolicyConfig
from uav_common.convert import quat_to_matrix

_POS = SLICES['UAV_Position_X_Y_Z']
_R = SLICES['UAV_Rotation_Matrix']
_ENV_Z = SLICES['UAV_Position_Env'].stop - 1
_RANGERS = SLICES['UAV_Ultrasonic_Sensors']


def shifted_aim(every, rot, goal, side, axes, config: PolicyConfig, gain, clip):
    """Compute the avoidance on a batch (numpy float64); both users below call it.

    ``every`` (B, 10) the rangers' proximity less the floor's (RangeArray order: 0 top,
    1 bottom, 2..9 around); ``rot`` (B, 3, 3) base_link -> world; ``goal`` (B, 3) target -
    position [m, world]; ``side`` (B,) the side kept so far (0 = choose now: towards the
    target's side of the push); ``axes`` (8, 3) the horizontal ranger axes [base_link];
    ``config``'s turn and fade; ``gain`` [m]; ``clip`` the actor's position clip (0 = none).
    Returns (aim + shift (B, 3), side (B,), shift (B, 3)); the caller keeps ``goal`` where no
    ranger sees anything.
    """
    excess = every[:, 2:]
    dirs = (rot @ axes.T)[:, :2]                           # (B, 2, 8) world xy of each axis
    dirs = dirs / np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-6)
    push = -(dirs * excess[:, None, :]).sum(axis=2)         # (B, 2) away from what is seen
    perp = np.stack([-push[:, 1], push[:, 0]], axis=1)
    choose = (side == 0.0) & (np.linalg.norm(push, axis=1) > 1e-9)
    towards = np.where((perp * goal[:, :2]).sum(axis=1) >= 0.0, 1.0, -1.0)
    side = np.where(choose, towards, side)
    dist = np.linalg.norm(goal, axis=1)
    fade = np.clip((dist - FADE_END_M) / max(config.avoid_fade - FADE_END_M, 1e-6), 0.0, 1.0)
    shift = np.empty_like(goal)
    shift[:, :2] = gain * fade[:, None] * (push + config.avoid_turn * side[:, None] * perp)
    shift[:, 2] = gain * fade * (every[:, 1] - every[:, 0])          # seen below: up
    aim = goal
    if clip > 0.0:
        far = dist > clip
        aim = np.where(far[:, None], goal * (clip / np.where(far, dist, 1.0))[:, None], goal)
    aim = aim * (1.0 - fade * excess.max(axis=1))[:, None]          # brake
    return aim + shift, side, shift


class Avoider:
    """The avoidance of :class:`uav_agent.setpoint.PolicyConfig` over one episode's states."""

    def __init__(self, config: PolicyConfig, airframe='thesis', position_clip=0.0):
        """Avoidance of ``config`` for ``airframe``'s rangers (hull, cone).

        ``position_clip`` [m]: the actor's observation clip (0 = none); the shift is added to
        the clipped aim.
        """
        self.config = config
        self.position_clip = float(position_clip)
        self.floor = ranger_floor(airframe, 1.0) if self.enabled else None
        self._axes = None if self.floor is None else self.floor.axes[2:].numpy()
        """(8, 3) horizontal ranger axes [base_link] (the floor model's)."""
        self._obs = torch.zeros(1, OBS_DIM)
        self.side = 0.0
        """Side of the sideways share (+1 left of the push, -1 right, 0 = none chosen)."""
        self.last_shift = np.zeros(3)
        """The last step's shift of the target [m, world]."""

    @property
    def enabled(self):
        """True when the gain is not zero."""
        return self.config.avoid_gain > 0.0

    def reset(self):
        """Start of an episode."""
        self.side = 0.0
        self.last_shift[:] = 0.0

    def excess(self, state):
        """Return the ten rangers' readings less the floor's (10,) and the rotation matrix."""
        rot = quat_to_matrix(state.orientation)
        o = self._obs
        o[0, _R] = torch.from_numpy(rot.reshape(9))
        o[0, _ENV_Z] = float(state.position[2])
        ranges = np.minimum(np.nan_to_num(np.asarray(state.ranges, dtype=np.float64),
                                          posinf=RANGE_MAX), RANGE_MAX)
        o[0, _RANGERS] = torch.from_numpy(1.0 - ranges / RANGE_MAX)
        return self.floor.excess(o, list(range(10)))[0].numpy(), rot

    def shift(self, state):
        """Return ``state`` with the target the actor should see (``state`` if off)."""
        if not self.enabled:
            return state
        every, rot = self.excess(state)
        self.last_shift[:] = 0.0
        if every[2:].max() <= 0.0 or not self.config.avoid_keep_side:
            self.side = 0.0             # nothing around: the next obstacle chooses afresh
        if every.max() <= 0.0:
            return state
        position = np.asarray(state.position, dtype=np.float64)
        goal = np.asarray(state.target, dtype=np.float64) - position
        aim, side, shift = shifted_aim(every[None], rot[None], goal[None],
                                       np.array([self.side]), self._axes, self.config,
                                       self.config.avoid_gain, self.position_clip)
        self.side = float(side[0])
        self.last_shift[:] = shift[0]
        return replace(state, target=position + aim[0])


class ObservationShift:
    """The avoidance on a batch of observations (torch), memoryless: the anchor's teacher.

    ``sac.anchor_avoid_gain`` compares the actor with its start actor flown with the
    avoidance: a_0(shift(s)). The arithmetic of :meth:`Avoider.shift` (:func:`shifted_aim`)
    on what the observation holds (position error, rotation, rangers as proximity,
    altitude), its target turned back into the observation's position error; ``side`` is
    chosen afresh at each state (the rule
    :class:`Avoider` applies when an obstacle comes into view: towards the target's side),
    since a replayed state carries no memory. Needs the rangers as proximity,
    ``position_knee`` 0 and, with a ``position_clip`` c > 0, FADE_END_M < ``avoid_fade`` <= c
    (the fade reads the clipped distance): :func:`check_teacher`.
    """

    def __init__(self, gain, config: PolicyConfig, observation, airframe='thesis'):
        """Shift by ``gain`` [m] (``config``'s turn and fade) the vectors of ``observation``.

        ``observation``: the :class:`uav_agent.observation.ObservationConfig` they were built
        with.
        """
        check_teacher(config, observation)
        self.config = config
        self.gain = float(gain)
        self.scale = float(observation.position_scale)
        self.clip = float(observation.position_clip)
        self.floor = ranger_floor(airframe, observation.env_position_scale)
        self._axes = self.floor.axes[2:].double().numpy()   # (8, 3) horizontal axes

    def __call__(self, obs):
        """Return a copy of ``obs`` (B, 54) whose position error is the shifted target's."""
        every = self.floor.excess(obs, list(range(10))).double().numpy()      # (B, 10)
        o = obs.detach().double().numpy()
        rot = o[:, _R].reshape(-1, 3, 3)
        goal = -o[:, _POS] / self.scale                           # target - position (clipped)
        aim, _, _ = shifted_aim(every, rot, goal, np.zeros(len(o)), self._axes, self.config,
                                self.gain, self.clip)
        err = -aim
        if self.clip > 0:
            norm = np.linalg.norm(err, axis=1, keepdims=True)
            err = np.where(norm > self.clip, err * (self.clip / np.maximum(norm, 1e-9)), err)
        err = np.where((every.max(axis=1) > 0)[:, None], err * self.scale, o[:, _POS])
        out = obs.clone()
        out[:, _POS] = torch.from_numpy(err).to(obs.dtype)
        return out


def check_teacher(policy: PolicyConfig, observation):
    """Refuse a config :class:`ObservationShift` cannot read (``sac.anchor_avoid_gain``)."""
    user = 'sac.anchor_avoid_gain'
    if observation.ranger_encoding != 'proximity':
        raise AgentConfigError(f'{user} needs observation.ranger_encoding proximity, got '
                               f'{observation.ranger_encoding!r}')
    if observation.position_knee > 0:
        raise AgentConfigError(f'{user} needs observation.position_knee 0 (it reads the '
                               f'position error back), got {observation.position_knee}')
    policy.check_fade(user)
    if observation.position_clip > 0 and policy.avoid_fade > observation.position_clip:
        raise AgentConfigError(f'{user} needs policy.avoid_fade ({policy.avoid_fade} m) <= '
                               f'observation.position_clip ({observation.position_clip} m): '
                               f'the fade reads the clipped distance')
