"""Scenes as data: one YAML per scenario, parsed into frozen dataclasses, built into PyBullet.

A scene file (``uav_sim/data/scenes/<name>.yaml``) has the keys::

    name: SC2
    extends: SC1                # optional parent scene; its bodies and people are kept, the
                                # child's bodies/people are appended, other keys override
    flight_limit: {xmin, xmax, ymin, ymax, zmin, zmax}    # [m, world ENU]
    start_grid: {x: [low, high, n], y: [...], z: [...], angles: [low, high, n]}  # [m], [rad]
    fixed_start: {position: [x, y, z], rpy: [r, p, y]}    # the 'fixed' sampler's start
    target: {position: [x, y, z]}                         # a fixed target, or
    target: {bases: [B1, ...], height: 1.0}               # above a base drawn by the RNG [m]
    bodies:   # static bodies; shape box (half_extents) | cylinder (radius, length) | sphere
              # (radius) | plane (half_extents of its visual slab; collision is the infinite
              # plane z = position.z + half_extents.z, which rays test ~10x faster than a box)
      - {name: pipe_1, shape: cylinder, radius: 0.1, length: 4.0, position: [...],
         rpy: [...], color: [r, g, b], texture: floor_checker.png}  # in data/textures/
    people:   # kinematic capsules walking along closed paths
      - {name: person_1, radius: 0.2, height: 1.75, speed: 1.3, path: [[x, y], ...]}

Pure Python (numpy, yaml, pybullet), no rclpy.
"""
import bisect
from dataclasses import dataclass
import functools
import math
from pathlib import Path

import numpy as np
import yaml

from uav_common.convert import quat_to_matrix, rpy_to_quat

SCENE_DIR = Path(__file__).resolve().parent / 'data' / 'scenes'
TEXTURE_DIR = Path(__file__).resolve().parent / 'data' / 'textures'
SCENARIOS = ('SC0', 'SC1', 'SC2', 'SC3')
_SHAPES = ('box', 'cylinder', 'sphere', 'plane')


class SceneError(ValueError):
    """A scene file that cannot be used; the message names file, key and value."""


@dataclass(frozen=True)
class ArenaBounds:
    """The flight limit set by the corner rods [m, world ENU]."""

    xmin: float
    """Lower x bound [m]."""
    xmax: float
    """Upper x bound [m]."""
    ymin: float
    """Lower y bound [m]."""
    ymax: float
    """Upper y bound [m]."""
    zmin: float
    """Lower z bound [m]."""
    zmax: float
    """Upper z bound [m]."""

    def contains(self, p):
        """Return True if position ``p`` (3,) [m, world] is inside (bounds included)."""
        return bool(self.xmin <= p[0] <= self.xmax and self.ymin <= p[1] <= self.ymax
                    and self.zmin <= p[2] <= self.zmax)


@dataclass(frozen=True)
class AxisGrid:
    """One axis of the start grid: ``linspace(low, high, n)`` (discretized) or ``U[low, high]``."""

    low: float
    """Lower bound [m or rad]."""
    high: float
    """Upper bound [m or rad]."""
    n: int
    """Number of discrete values (discretized_uniform sampler)."""

    def values(self):
        """Return the discrete values, (n,) float64."""
        return np.linspace(self.low, self.high, self.n)


@dataclass(frozen=True)
class BodySpec:
    """A static body of the scene."""

    name: str
    """Name reported in collisions (``VehicleStatus.collision_with``)."""
    shape: str
    """``box`` | ``cylinder`` (axis along local z) | ``sphere`` | ``plane`` (floor)."""
    size: tuple
    """box, plane: half extents (3,) [m]; cylinder: (radius, length) [m]; sphere: (radius,)."""
    position: tuple
    """Centre [m, world], (3,)."""
    rpy: tuple
    """Orientation, roll-pitch-yaw [rad], (3,)."""
    color: tuple
    """RGBA in [0, 1], (4,)."""
    texture: str = ''
    """Absolute path of a texture image ('' = plain colour)."""


@dataclass(frozen=True)
class PersonSpec:
    """A walking person: one kinematic capsule moving along a closed polyline."""

    name: str
    """Name reported in collisions."""
    radius: float
    """Capsule radius [m]."""
    height: float
    """Total height, feet to head [m]."""
    speed: float
    """Walking speed along the path [m/s]."""
    path: tuple
    """Closed path corners ((x, y), ...) [m, world]; the last corner connects to the first."""


@dataclass(frozen=True)
class Scene:
    """A parsed scenario."""

    name: str
    """Scenario name (SC0..SC3 or the file stem)."""
    source: str
    """File it was read from."""
    flight_limit: ArenaBounds
    """Flight limit [m, world]."""
    start_grid: tuple
    """(x, y, z, angles) :class:`AxisGrid` of the start sampler."""
    fixed_start: tuple
    """(position (3,), rpy (3,)) of the 'fixed' sampler."""
    target_position: tuple
    """Fixed target [m, world] (3,), or None when the target is drawn above a base."""
    target_bases: tuple
    """Names of the bases a target may be drawn above (when target_position is None)."""
    target_height: float
    """Height of a base target above the base's top [m]."""
    bodies: tuple
    """Static :class:`BodySpec` bodies."""
    people: tuple
    """:class:`PersonSpec` walking people."""


def _err(source, key, msg):
    return SceneError(f'{source}: {key}: {msg}')


def _floats(value, n, source, key):
    if (not isinstance(value, (list, tuple)) or len(value) != n
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in value)):
        raise _err(source, key, f'{value!r} must be a list of {n} finite numbers')
    return tuple(float(v) for v in value)


def _positive(value, source, key):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise _err(source, key, f'{value!r} must be a number > 0')
    return float(value)


def _read_yaml(path):
    with open(path, encoding='utf-8') as stream:
        try:
            data = yaml.safe_load(stream)
        except yaml.YAMLError as exc:
            raise SceneError(f'{path}: invalid YAML: {exc}') from exc
    if not isinstance(data, dict):
        raise SceneError(f'{path}: top level must be a mapping')
    return data


def _scene_path(name_or_path):
    path = Path(str(name_or_path))
    if path.suffix in ('.yaml', '.yml'):
        return path
    return SCENE_DIR / f'{name_or_path}.yaml'


def _merged(name_or_path, depth=0):
    path = _scene_path(name_or_path)
    if not path.is_file():
        raise SceneError(f'unknown scenario {str(name_or_path)!r} (no file {path}); '
                         f'packaged: {list(SCENARIOS)}')
    if depth > 8:
        raise SceneError(f'{path}: extends: chain deeper than 8 (a cycle?)')
    data = _read_yaml(path)
    known = {'name', 'extends', 'flight_limit', 'start_grid', 'fixed_start', 'target', 'bodies',
             'people'}
    unknown = sorted(set(data) - known)
    if unknown:
        raise SceneError(f'{path}: unknown keys {unknown}')
    parent = data.get('extends')
    if parent is None:
        merged = {'bodies': [], 'people': []}
    else:
        # a parent is looked up next to the child first, then among the packaged scenes
        local = path.parent / (str(parent) if str(parent).endswith(('.yaml', '.yml'))
                               else f'{parent}.yaml')
        merged, _ = _merged(local if local.is_file() else parent, depth + 1)
        merged = dict(merged)
    for key, value in data.items():
        if key in ('bodies', 'people'):
            if not isinstance(value, list):
                raise _err(path, key, 'must be a list')
            merged[key] = list(merged.get(key, [])) + value
        elif key != 'extends':
            merged[key] = value
    return merged, path


def _body(item, source, index):
    key = f'bodies[{index}]'
    if not isinstance(item, dict):
        raise _err(source, key, 'must be a mapping')
    name = item.get('name')
    if not isinstance(name, str) or not name:
        raise _err(source, key + '.name', f'{name!r} must be a non-empty string')
    shape = item.get('shape')
    if shape not in _SHAPES:
        raise _err(source, key + '.shape', f'{shape!r} not one of {_SHAPES}')
    if shape in ('box', 'plane'):
        size = _floats(item.get('half_extents'), 3, source, key + '.half_extents')
    elif shape == 'cylinder':
        size = (_positive(item.get('radius'), source, key + '.radius'),
                _positive(item.get('length'), source, key + '.length'))
    else:
        size = (_positive(item.get('radius'), source, key + '.radius'),)
    color = item.get('color', [0.6, 0.6, 0.6])
    color = _floats(color, len(color) if isinstance(color, list) and len(color) in (3, 4) else 3,
                    source, key + '.color')
    texture = item.get('texture', '')
    if texture:
        tex_path = TEXTURE_DIR / str(texture)
        if not tex_path.is_file():
            raise _err(source, key + '.texture', f'{texture!r}: no file {tex_path}')
        texture = str(tex_path)
    return BodySpec(name=name, shape=shape, size=size, texture=texture,
                    position=_floats(item.get('position'), 3, source, key + '.position'),
                    rpy=_floats(item.get('rpy', [0.0, 0.0, 0.0]), 3, source, key + '.rpy'),
                    color=color + (1.0,) * (4 - len(color)))


def _person(item, source, index):
    key = f'people[{index}]'
    if not isinstance(item, dict):
        raise _err(source, key, 'must be a mapping')
    name = item.get('name')
    if not isinstance(name, str) or not name:
        raise _err(source, key + '.name', f'{name!r} must be a non-empty string')
    path = item.get('path')
    if not isinstance(path, list) or len(path) < 2:
        raise _err(source, key + '.path', 'needs at least two [x, y] corners')
    corners = tuple(_floats(c, 2, source, f'{key}.path[{i}]') for i, c in enumerate(path))
    radius = _positive(item.get('radius'), source, key + '.radius')
    height = _positive(item.get('height'), source, key + '.height')
    if height <= 2 * radius:
        raise _err(source, key + '.height', f'{height} must exceed 2 x radius {radius}')
    return PersonSpec(name=name, radius=radius, height=height,
                      speed=_positive(item.get('speed'), source, key + '.speed'), path=corners)


def load_scene(name_or_path):
    """Parse a packaged scenario (``'SC0'``..``'SC3'``) or a scene YAML path into a :class:`Scene`.

    Raises :class:`SceneError` naming file and key for anything malformed.
    """
    data, path = _merged(name_or_path)
    source = str(path)
    for key in ('flight_limit', 'start_grid', 'fixed_start', 'target'):
        if key not in data:
            raise _err(source, key, 'missing (in the file and its extends chain)')
    lim = data['flight_limit']
    if not isinstance(lim, dict):
        raise _err(source, 'flight_limit', 'must be a mapping')
    vals = {}
    for k in ('xmin', 'xmax', 'ymin', 'ymax', 'zmin', 'zmax'):
        v = lim.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _err(source, f'flight_limit.{k}', f'{v!r} must be a finite number')
        vals[k] = float(v)
    for a in 'xyz':
        if vals[a + 'min'] >= vals[a + 'max']:
            raise _err(source, 'flight_limit', f'{a}min {vals[a + "min"]} >= {a}max')
    grid_data = data['start_grid']
    if not isinstance(grid_data, dict):
        raise _err(source, 'start_grid', 'must be a mapping')
    grid = []
    for axis in ('x', 'y', 'z', 'angles'):
        low, high, n = _floats(grid_data.get(axis), 3, source, f'start_grid.{axis}')
        if n < 1 or n != int(n) or low > high:
            raise _err(source, f'start_grid.{axis}', f'{[low, high, n]} needs low <= high, n >= 1')
        grid.append(AxisGrid(low, high, int(n)))
    fixed = data['fixed_start']
    if not isinstance(fixed, dict):
        raise _err(source, 'fixed_start', 'must be a mapping')
    fixed_start = (_floats(fixed.get('position'), 3, source, 'fixed_start.position'),
                   _floats(fixed.get('rpy', [0.0, 0.0, 0.0]), 3, source, 'fixed_start.rpy'))
    bodies = tuple(_body(b, source, i) for i, b in enumerate(data.get('bodies', [])))
    people = tuple(_person(p, source, i) for i, p in enumerate(data.get('people', [])))
    names = [b.name for b in bodies] + [p.name for p in people]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise _err(source, 'bodies/people', f'duplicate names {dupes}')
    target = data['target']
    if not isinstance(target, dict):
        raise _err(source, 'target', 'must be a mapping')
    if 'position' in target:
        target_position = _floats(target['position'], 3, source, 'target.position')
        bases, height = (), 0.0
    else:
        target_position = None
        bases = target.get('bases')
        if not isinstance(bases, list) or not bases:
            raise _err(source, 'target', 'needs position: [x, y, z] or bases: [names]')
        missing = [b for b in bases if b not in names]
        if missing:
            raise _err(source, 'target.bases', f'{missing} are not bodies of the scene')
        bases = tuple(bases)
        height = _positive(target.get('height'), source, 'target.height')
    return Scene(name=str(data.get('name', path.stem)), source=source,
                 flight_limit=ArenaBounds(**vals), start_grid=tuple(grid),
                 fixed_start=fixed_start, target_position=target_position,
                 target_bases=bases, target_height=height, bodies=bodies, people=people)


class PersonPath:
    """Arc-length parametrised closed polyline of one person, (x, y) [m] at distance s [m]."""

    def __init__(self, spec):
        """Precompute segment lengths and headings of ``spec.path`` (closed)."""
        pts = [tuple(p) for p in spec.path]
        if len(pts) == 2:
            pts = [pts[0], pts[1]]                      # out and back along one segment
        self._a = pts
        self._b = pts[1:] + pts[:1]
        self._seg = [math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(self._a, self._b)]
        self._cum = [0.0]
        for length in self._seg:
            self._cum.append(self._cum[-1] + length)
        self._heading = [math.atan2(b[1] - a[1], b[0] - a[0]) for a, b in zip(self._a, self._b)]
        self.length = self._cum[-1]
        """Loop length [m]."""
        if self.length <= 0:
            raise SceneError(f'{spec.name}: path has zero length')

    def at(self, s):
        """Position (x, y) [m] and heading [rad] at arc length ``s`` [m] (wraps)."""
        s = s % self.length
        i = min(max(bisect.bisect_right(self._cum, s) - 1, 0), len(self._seg) - 1)
        f = (s - self._cum[i]) / self._seg[i] if self._seg[i] > 0 else 0.0
        (ax, ay), (bx, by) = self._a[i], self._b[i]
        return ax + f * (bx - ax), ay + f * (by - ay), self._heading[i]

    def xy(self, s):
        """Positions (..., 2) [m] at arc lengths ``s`` (an array, any shape; wraps): :meth:`at`."""
        s = np.asarray(s, dtype=np.float64) % self.length
        cum = np.asarray(self._cum)
        seg = np.asarray(self._seg)
        i = np.clip(np.searchsorted(cum, s, side='right') - 1, 0, len(seg) - 1)
        f = np.where(seg[i] > 0, (s - cum[i]) / np.where(seg[i] > 0, seg[i], 1.0), 0.0)
        a, b = np.asarray(self._a, dtype=np.float64), np.asarray(self._b, dtype=np.float64)
        return a[i] + f[..., None] * (b[i] - a[i])


def build_scene(scene, pb, cid):
    """Create the static bodies and people of ``scene`` in PyBullet client ``cid``.

    Returns ``(names, people)``: ``names`` maps body id -> name (static bodies and people),
    ``people`` is a list of ``(body id, PersonSpec, PersonPath)``.
    """
    names = {}
    textures = {}
    for body in scene.bodies:
        quat = pb.getQuaternionFromEuler(body.rpy)
        if body.shape == 'box':
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=body.size, physicsClientId=cid)
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=body.size, rgbaColor=body.color,
                                       physicsClientId=cid)
        elif body.shape == 'plane':
            # collision: the plane through the slab's top face; visual: the slab
            col = pb.createCollisionShape(pb.GEOM_PLANE, planeNormal=(0.0, 0.0, 1.0),
                                          collisionFramePosition=(0.0, 0.0, body.size[2]),
                                          physicsClientId=cid)
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=body.size, rgbaColor=body.color,
                                       physicsClientId=cid)
        elif body.shape == 'cylinder':
            col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=body.size[0],
                                          height=body.size[1], physicsClientId=cid)
            vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=body.size[0],
                                       length=body.size[1], rgbaColor=body.color,
                                       physicsClientId=cid)
        else:
            col = pb.createCollisionShape(pb.GEOM_SPHERE, radius=body.size[0],
                                          physicsClientId=cid)
            vis = pb.createVisualShape(pb.GEOM_SPHERE, radius=body.size[0],
                                       rgbaColor=body.color, physicsClientId=cid)
        uid = pb.createMultiBody(0.0, col, vis, body.position, quat, physicsClientId=cid)
        if body.texture:
            if body.texture not in textures:
                textures[body.texture] = pb.loadTexture(body.texture, physicsClientId=cid)
            pb.changeVisualShape(uid, -1, textureUniqueId=textures[body.texture],
                                 rgbaColor=(1.0, 1.0, 1.0, 1.0), physicsClientId=cid)
        names[uid] = body.name
    people = []
    for person in scene.people:
        length = person.height - 2 * person.radius
        col = pb.createCollisionShape(pb.GEOM_CAPSULE, radius=person.radius, height=length,
                                      physicsClientId=cid)
        vis = pb.createVisualShape(pb.GEOM_CAPSULE, radius=person.radius, length=length,
                                   rgbaColor=(0.85, 0.6, 0.45, 1.0), physicsClientId=cid)
        path = PersonPath(person)
        x, y, _ = path.at(0.0)
        uid = pb.createMultiBody(0.0, col, vis, (x, y, person.height / 2), physicsClientId=cid)
        names[uid] = person.name
        people.append((uid, person, path))
    return names, people


#: the scene every scenario extends: its bodies are the arena's fixtures
ARENA_SCENE = 'arena'
#: kinds of collision body (:func:`body_kind`)
BODY_KINDS = ('obstacle', 'person', 'floor', 'arena')


def body_kind(scene, name):
    """Kind of the body ``name`` of ``scene`` (a ``VehicleStatus.collision_with``).

    ``person`` (a walking person), ``floor`` (a plane), ``arena`` (a fixture of the arena
    every scenario extends: corner rods, bases), ``obstacle`` (a body the scenario adds, or one
    the scene does not name); '' for no body.
    """
    if not name:
        return ''
    if any(p.name == name for p in scene.people):
        return 'person'
    body = next((b for b in scene.bodies if b.name == name), None)
    if body is not None and body.shape == 'plane':
        return 'floor'
    if name in _arena_names():
        return 'arena'
    return 'obstacle'


@functools.lru_cache(maxsize=1)
def _arena_names():
    return frozenset(b.name for b in load_scene(ARENA_SCENE).bodies)


def body_distance(body, points):
    """Signed distance [m] of ``points`` (N, 3) [world] to a static body (< 0 inside), (N,).

    Planes are the half-space below their top face.
    """
    q = (np.asarray(points, dtype=np.float64) - np.asarray(body.position)) @ \
        quat_to_matrix(rpy_to_quat(body.rpy))                     # into the body frame
    if body.shape == 'sphere':
        return np.linalg.norm(q, axis=1) - body.size[0]
    if body.shape == 'plane':
        return q[:, 2] - body.size[2]
    if body.shape == 'box':
        d = np.abs(q) - np.asarray(body.size)
    else:   # cylinder, axis along local z
        d = np.stack([np.hypot(q[:, 0], q[:, 1]) - body.size[0],
                      np.abs(q[:, 2]) - body.size[1] / 2], axis=1)
    return np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(axis=1), 0.0)


def segment_clearance(scene, a, b, step=0.05):
    """Smallest distance [m] from the segment a -> b to a static body other than the floor.

    Sampled every ``step`` metres along the segment (exact at the samples; between them off
    by at most step / 2). People are not counted (they move). inf when nothing but the floor.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    n = max(2, int(math.ceil(np.linalg.norm(b - a) / step)) + 1)
    points = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    dists = [body_distance(body, points).min() for body in scene.bodies
             if body.shape != 'plane']
    return float(min(dists)) if dists else math.inf
