"""What the rangers would read without obstacles, from an observation batch alone (torch).

The rangers also see the floor: a cone of full angle ``fov`` whose axis points e below the
horizon reaches the floor at ``h / sin(e + fov / 2)`` (h the ranger's altitude; straight down
at most). :class:`RangerFloor` predicts that reading from the rotation matrix and the altitude
in the observation (``UAV_Position_Env``); a ranger that reads nearer than the floor (by more
than :data:`FLOOR_MARGIN`) sees an obstacle. From that:

- :meth:`RangerFloor.obstacle_proximity`: how near an obstacle is (the gate of
  ``sac.anchor_release``), ~0 in an empty arena at any attitude;
- :meth:`RangerFloor.without_obstacles`: the observation with each such reading replaced by
  the floor's, the state as it would read with the obstacles removed (where
  ``sac.anchor_free_space`` compares the actor with its start).

Training-side only: the actor never sees these. No rclpy.
"""
import math

import torch

from uav_agent.observation import AROUND_RANGERS, RANGE_MAX, SLICES

_R = SLICES['UAV_Rotation_Matrix']
_ENV = SLICES['UAV_Position_Env']
_RANGERS = SLICES['UAV_Ultrasonic_Sensors']
_AROUND = [i - _RANGERS.start for i in AROUND_RANGERS]
FLOOR_MARGIN = 0.05
"""Proximity above the predicted floor's that still counts as floor. The prediction is the
cone's lowest edge, which the simulator's 16 rays reach only approximately: they read the
floor as far or farther (up to 0.24 proximity less where the cone barely dips below the
horizon), so the floor alone never reads as an obstacle; where a ranger does see one,
:meth:`RangerFloor.without_obstacles` writes the predicted floor, which may read up to that
much nearer than the rays would."""


class RangerFloor:
    """The floor as the ten rangers of one airframe see it (proximity encoding)."""

    def __init__(self, axes, offsets, fov, env_position_scale):
        """Keep the geometry.

        ``axes`` (10, 3) unit ranger axes [base_link] and ``offsets`` (10,) distance of each
        origin from base_link along its axis [m] (uav_sim.sensors); ``fov`` full cone angle
        [rad]; ``env_position_scale`` of the observation config.
        """
        self.axes = torch.as_tensor(axes, dtype=torch.float32)
        self.offsets = torch.as_tensor(offsets, dtype=torch.float32)
        self.fov = float(fov)
        self.env_position_scale = float(env_position_scale)

    def floor(self, obs):
        """Proximity (B, 10) each ranger reads from the floor alone (0 = out of range)."""
        r_z = obs[:, _R.start + 6:_R.start + 9]                      # third row of R
        axis_z = (r_z @ self.axes.T).clamp(-1.0, 1.0)                # world z of each axis
        down = (self.fov / 2 - torch.asin(axis_z)).clamp(max=math.pi / 2)
        base = obs[:, _ENV.stop - 1:_ENV.stop] / self.env_position_scale
        height = (base + self.offsets * axis_z).clamp(min=0.0)       # each origin's altitude
        reach = height / torch.sin(down).clamp(min=1e-6)
        prox = (1.0 - reach / RANGE_MAX).clamp(min=0.0)
        return torch.where(down > 0, prox, torch.zeros_like(prox))

    def _excess(self, obs, floor):
        return obs[:, _RANGERS] - floor - FLOOR_MARGIN

    def excess(self, obs, rangers=_AROUND):
        """Proximity of each ranger (B, len(rangers)) the floor does not explain, in [0, 1].

        ``rangers``: RangeArray indices (default: the eight horizontal ones).
        """
        return self._excess(obs, self.floor(obs))[:, rangers].clamp(0.0, 1.0)

    def obstacle_proximity(self, obs):
        """Largest horizontal ranger proximity the floor does not explain (B,), in [0, 1]."""
        return self.excess(obs).max(-1).values

    def without_obstacles(self, obs):
        """Return a copy of ``obs`` whose rangers read the floor where they saw an obstacle."""
        floor = self.floor(obs)
        rangers = obs[:, _RANGERS]
        out = obs.clone()
        out[:, _RANGERS] = torch.where(self._excess(obs, floor) > 0, floor, rangers)
        return out


def ranger_floor(airframe, env_position_scale):
    """Return the :class:`RangerFloor` of an airframe's rangers.

    The simulator's geometry: uav_sim's ranger axes and default cone, the airframe's hull.
    """
    from uav_sim.airframe import load_airframe
    from uav_sim.sensors import ranger_axes, ranger_origins
    from uav_sim.world import WorldConfig
    origins = ranger_origins(load_airframe(airframe).hull_half_extents)
    return RangerFloor(ranger_axes(), (origins ** 2).sum(-1) ** 0.5, WorldConfig.ranger_fov,
                       env_position_scale)
