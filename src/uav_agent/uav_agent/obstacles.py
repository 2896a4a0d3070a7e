"""How near an obstacle is, from an observation batch alone (torch, no rclpy).

The eight horizontal rangers also see the floor when the vehicle tilts or flies low: a 30 deg
cone pitched down by e reaches the floor at ``z / sin(e + fov / 2)``. :func:`obstacle_proximity`
subtracts the proximity the floor explains (from the rotation matrix and the altitude in the
observation) from each ranger's reading, so it reads ~0 in an empty arena at any attitude and
rises towards 1 only near something standing on the floor. Used to gate the anchor of a stage
fine-tuning (``sac.anchor_release``); training-side only, the actor never sees it.
"""
import torch

from uav_agent.observation import AROUND_RANGERS, RANGE_MAX, SLICES

#: rows of R (base_link -> world) in the observation: its third row gives world z of body axes
_R = SLICES['UAV_Rotation_Matrix']
_ENV = SLICES['UAV_Position_Env']
_FLOOR_MARGIN = 0.05
"""Proximity above the floor's that is still counted as floor (the cone's rays do not reach
exactly its lowest edge)."""


def _around_axes():
    angles = torch.arange(8, dtype=torch.float32) * (torch.pi / 4)
    return torch.cos(angles), torch.sin(angles)


_COS, _SIN = _around_axes()


def floor_proximity(obs, env_position_scale, fov, offsets):
    """Proximity (B, 8) each horizontal ranger reads from the floor alone (0 = out of range).

    ``obs`` (B, 54) with the rotation matrix and ``UAV_Position_Env`` enabled;
    ``env_position_scale`` of the observation config; ``fov`` the rangers' full cone [rad];
    ``offsets`` (8,) how far each ranger's origin sits from base_link along its axis [m]
    (uav_sim.sensors.ranger_origins).
    """
    r20, r21 = obs[:, _R.start + 6:_R.start + 7], obs[:, _R.start + 7:_R.start + 8]
    axis_z = (r20 * _COS + r21 * _SIN).clamp(-1.0, 1.0)          # world z of each axis
    down = -(torch.asin(axis_z) - fov / 2)                         # lowest ray's depression
    base = obs[:, _ENV.stop - 1:_ENV.stop] / env_position_scale
    height = (base + offsets * axis_z).clamp(min=0.0)             # each origin's altitude
    reach = height / torch.sin(down).clamp(min=1e-6)
    floor = (1.0 - reach / RANGE_MAX).clamp(min=0.0)
    return torch.where(down > 0, floor, torch.zeros_like(floor))


def obstacle_proximity(obs, env_position_scale, fov, offsets):
    """Largest horizontal ranger proximity not explained by the floor (B,), in [0, 1].

    Arguments as :func:`floor_proximity`.
    """
    cols = list(AROUND_RANGERS)
    excess = obs[:, cols] - floor_proximity(obs, env_position_scale, fov, offsets) - \
        _FLOOR_MARGIN
    return excess.max(-1).values.clamp(0.0, 1.0)


def ranger_gate(airframe, env_position_scale):
    """Return :func:`obstacle_proximity` for an airframe's rangers (obs -> (B,)).

    The simulator's ranger geometry: uav_sim's default cone and the airframe's hull.
    """
    import functools
    from uav_sim.airframe import load_airframe
    from uav_sim.sensors import ranger_origins
    from uav_sim.world import WorldConfig
    hull = load_airframe(airframe).hull_half_extents
    offsets = torch.as_tensor(
        (ranger_origins(hull)[2:] ** 2).sum(-1) ** 0.5, dtype=torch.float32)
    return functools.partial(obstacle_proximity, env_position_scale=env_position_scale,
                             fov=WorldConfig.ranger_fov, offsets=offsets)
