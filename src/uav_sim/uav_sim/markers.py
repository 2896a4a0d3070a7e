"""Scene markers for RViz / Foxglove (``scene/markers``, ``scene/people``): pure, no rclpy.

One :class:`MarkerSpec` per static body (box, cylinder, sphere; the floor plane as a thin
box), for the target (a sphere of the success radius, 0.3 m) and for the flight limit (the
box's 12 edges as a line list): the scene of an episode; and one per walking person (a
cylinder of its capsule's radius and height), which moves. All in ``world``; the node turns
them into visualization_msgs/MarkerArray messages.
"""
from dataclasses import dataclass
import math

from uav_common.convert import rpy_to_quat

#: visualization_msgs/Marker types used here
CUBE, SPHERE, CYLINDER, LINE_LIST = 1, 2, 3, 5
TARGET_RADIUS_M = 0.3
"""Drawn radius of the target sphere [m] (the evaluation's success radius)."""


@dataclass(frozen=True)
class MarkerSpec:
    """One marker in ``world``."""

    ns: str
    """Marker namespace: bodies | people | target | flight_limit."""
    id: int
    """Id within ``ns``."""
    type: int
    """visualization_msgs/Marker type."""
    position: tuple
    """Centre [m, world], (3,)."""
    orientation: tuple
    """Quaternion (x, y, z, w)."""
    scale: tuple
    """Size [m], (3,) (line list: x = line width)."""
    color: tuple
    """RGBA in [0, 1], (4,)."""
    points: tuple = ()
    """Line list end points [m, world] (pairs)."""
    text: str = ''
    """The body's or person's name."""


def _body(i, b):
    q = tuple(rpy_to_quat(b.rpy))
    if b.shape in ('box', 'plane'):
        hx, hy, hz = b.size
        return MarkerSpec('bodies', i, CUBE, tuple(b.position), q,
                          (2 * hx, 2 * hy, max(2 * hz, 0.01)), tuple(b.color), text=b.name)
    if b.shape == 'cylinder':
        r, length = b.size
        return MarkerSpec('bodies', i, CYLINDER, tuple(b.position), q, (2 * r, 2 * r, length),
                          tuple(b.color), text=b.name)
    r = b.size[0]
    return MarkerSpec('bodies', i, SPHERE, tuple(b.position), q, (2 * r,) * 3, tuple(b.color),
                      text=b.name)


def _edges(a):
    corners = [(x, y, z) for x in (a.xmin, a.xmax) for y in (a.ymin, a.ymax)
               for z in (a.zmin, a.zmax)]
    pts = []
    for i, p in enumerate(corners):
        for q in corners[i + 1:]:
            if sum(u != v for u, v in zip(p, q)) == 1:     # differ in one axis: an edge
                pts += [p, q]
    return tuple(pts)


def static_markers(scene):
    """Markers of what does not move in an episode: bodies and the flight limit."""
    out = [_body(i, b) for i, b in enumerate(scene.bodies)]
    a = scene.flight_limit
    bounds = (a.xmin, a.xmax, a.ymin, a.ymax, a.zmin, a.zmax) if a is not None else ()
    if bounds and all(math.isfinite(v) for v in bounds):
        out.append(MarkerSpec('flight_limit', 0, LINE_LIST, (0.0, 0.0, 0.0),
                              (0.0, 0.0, 0.0, 1.0), (0.02, 0.0, 0.0), (1.0, 0.6, 0.0, 0.8),
                              points=_edges(a)))
    return out


def target_marker(target):
    """Return the marker of the episode's ``target`` [m, world]."""
    return MarkerSpec('target', 0, SPHERE, tuple(float(v) for v in target), (0.0, 0.0, 0.0, 1.0),
                      (2 * TARGET_RADIUS_M,) * 3, (0.1, 0.9, 0.2, 0.5))


def people_markers(people_poses):
    """Markers of the walking people, from ``World.people_poses()``."""
    return [MarkerSpec('people', i, CYLINDER, (x, y, spec.height / 2),
                       tuple(rpy_to_quat((0.0, 0.0, heading))),
                       (2 * spec.radius, 2 * spec.radius, spec.height), (0.9, 0.4, 0.3, 1.0),
                       text=spec.name)
            for i, (spec, x, y, heading) in enumerate(people_poses)]
