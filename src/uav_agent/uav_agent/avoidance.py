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
Off unless ``PolicyConfig.avoid_gain`` > 0; training never uses it. No rclpy.
"""
from dataclasses import replace

import numpy as np
import torch

from uav_agent.observation import OBS_DIM, RANGE_MAX, SLICES
from uav_agent.obstacles import ranger_floor
from uav_agent.setpoint import PolicyConfig
from uav_common.convert import quat_to_matrix

_R = SLICES['UAV_Rotation_Matrix']
_ENV_Z = SLICES['UAV_Position_Env'].stop - 1
_RANGERS = SLICES['UAV_Ultrasonic_Sensors']
FADE_END_M = 0.3
"""Distance to the target [m] at which the avoidance shift has faded to 0."""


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
