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
the target's side of the push, and kept until none is in their view (no dithering in front of
an obstacle straight ahead). The avoidance reads the rangers as measured, also where an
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
        cfg = self.config
        every, rot = self.excess(state)
        excess = every[2:]
        self.last_shift[:] = 0.0
        if excess.max() <= 0.0:
            self.side = 0.0             # nothing around: the next obstacle chooses afresh
        if every.max() <= 0.0:
            return state
        dirs = (rot @ self._axes.T)[:2]                  # (2, 8) world xy of each axis
        norms = np.linalg.norm(dirs, axis=0)
        dirs = dirs / np.maximum(norms, 1e-6)
        push = -(dirs * excess).sum(axis=1)
        position = np.asarray(state.position, dtype=np.float64)
        goal = np.asarray(state.target, dtype=np.float64) - position
        perp = np.array([-push[1], push[0]])
        if self.side == 0.0 and float(np.linalg.norm(push)) > 1e-9:
            self.side = 1.0 if float(perp @ goal[:2]) >= 0.0 else -1.0
        dist = float(np.linalg.norm(goal))
        fade = min(max((dist - FADE_END_M) / max(cfg.avoid_fade - FADE_END_M, 1e-6), 0.0), 1.0)
        self.last_shift[:2] = cfg.avoid_gain * fade * (push + cfg.avoid_turn * self.side * perp)
        self.last_shift[2] = cfg.avoid_gain * fade * (every[1] - every[0])   # below: up
        aim = goal
        if self.position_clip > 0.0 and dist > self.position_clip:
            aim = goal * (self.position_clip / dist)
        aim = aim * (1.0 - fade * float(excess.max()))                      # brake
        return replace(state, target=position + aim + self.last_shift)


class ObservationShift:
    """The avoidance on a batch of observations (torch), memoryless: the anchor's teacher.

    ``sac.anchor_avoid_gain`` compares the actor with its start actor flown with the
    avoidance: a_0(shift(s)). This is :meth:`Avoider.shift` written on what the observation
    holds (position error, rotation, rangers as proximity, altitude), its target turned back
    into the observation's position error; ``side`` is chosen afresh at each state (the rule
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
        self.gain = float(gain)
        self.turn = float(config.avoid_turn)
        self.fade = float(config.avoid_fade)
        self.scale = float(observation.position_scale)
        self.clip = float(observation.position_clip)
        self.floor = ranger_floor(airframe, observation.env_position_scale)
        self._axes = self.floor.axes[2:]                    # (8, 3) horizontal axes

    def __call__(self, obs):
        """Return a copy of ``obs`` (B, 54) whose position error is the shifted target's."""
        every = self.floor.excess(obs, list(range(10)))          # (B, 10)
        excess = every[:, 2:]
        rot = obs[:, _R].reshape(-1, 3, 3)
        dirs = (rot @ self._axes.T)[:, :2]                        # (B, 2, 8) world xy
        dirs = dirs / dirs.norm(dim=1, keepdim=True).clamp(min=1e-6)
        push = -(dirs * excess.unsqueeze(1)).sum(-1)              # (B, 2)
        goal = -obs[:, _POS] / self.scale                         # target - position (clipped)
        perp = torch.stack([-push[:, 1], push[:, 0]], -1)
        side = torch.where((perp * goal[:, :2]).sum(-1) >= 0.0, 1.0, -1.0)
        side = torch.where(push.norm(dim=-1) > 1e-9, side, torch.zeros_like(side))
        dist = goal.norm(dim=-1)
        fade = ((dist - FADE_END_M) / max(self.fade - FADE_END_M, 1e-6)).clamp(0.0, 1.0)
        shift = torch.cat([self.gain * fade.unsqueeze(-1) *
                           (push + self.turn * side.unsqueeze(-1) * perp),
                           (self.gain * fade * (every[:, 1] - every[:, 0])).unsqueeze(-1)], -1)
        aim = goal * (1.0 - fade * excess.max(-1).values).unsqueeze(-1)       # brake
        err = -(aim + shift)
        if self.clip > 0:
            norm = err.norm(dim=-1, keepdim=True)
            err = torch.where(norm > self.clip, err * (self.clip / norm.clamp(min=1e-9)), err)
        out = obs.clone()
        out[:, _POS] = torch.where((every.max(-1).values > 0).unsqueeze(-1),
                                   err * self.scale, obs[:, _POS])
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
