"""Sensor geometry and readout: ten ultrasonic rangers (ray cones) and two 64x64 RGB cameras.

Ranger order follows ``uav_msgs/RangeArray``: 0 top (+z), 1 bottom (-z), 2..9 around the hull in
the body xy-plane at yaw 0, 45, ..., 315 deg counter-clockwise from +x (base_link FLU).
Each ranger casts a fixed cone of rays (one along the axis plus a golden-angle spiral that
covers the cone's solid angle evenly) and reads the nearest hit, or +inf.
Departure from the thesis: CoppeliaSim's "randomized ray" volume re-draws 500 random rays each
reading; we use a fixed deterministic pattern (ray count a parameter) so that readings are
reproducible bit for bit and cheap (one ``rayTestBatch`` for all sensors, once per control step).
Pure Python (numpy, pybullet), no rclpy.
"""
import math

import numpy as np

RANGER_COUNT = 10
RANGER_NAMES = ('range_top', 'range_bottom') + tuple(f'range_around_{k * 45:03d}'
                                                     for k in range(8))
"""Sensor frame names, index order of RangeArray."""
RANGER_CLEARANCE = 0.005
"""Rays start this far outside the hull [m] so they never hit the vehicle itself."""
VEHICLE_GROUP = 4
"""Collision filter group bit of the vehicle. Rays are cast with a mask that excludes it: the
vehicle's box encloses every ray origin, and narrow-phase tests against it would cost ~40 %
of a ranger read for hits that cannot happen. (PyBullet's defaults: dynamic bodies group 1,
static bodies group 2.)"""
RAY_MASK = 0xFFFF & ~VEHICLE_GROUP


def ranger_axes():
    """Return the unit axis of each ranger [base_link FLU], (10, 3) float64."""
    axes = [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0)]
    for k in range(8):
        yaw = math.radians(45.0 * k)
        axes.append((math.cos(yaw), math.sin(yaw), 0.0))
    return np.array(axes)


def ranger_origins(hull_half_extents):
    """Return the origin of each ranger [m, base_link], (10, 3).

    That is where its axis leaves the hull box, plus :data:`RANGER_CLEARANCE` (so rays start
    outside the vehicle).
    """
    axes = ranger_axes()
    half = np.asarray(hull_half_extents, dtype=np.float64)
    with np.errstate(divide='ignore'):
        exit_dist = np.min(np.where(np.abs(axes) > 1e-12, half / np.abs(axes), np.inf), axis=1)
    return axes * (exit_dist + RANGER_CLEARANCE)[:, None]


def camera_mounts(hull_half_extents):
    """Return ``{'front' | 'floor': (offset [m], forward, up)}`` of the cameras [base_link].

    The front camera sits 1 cm ahead of the hull looking along +x (up +z); the floor camera 1 cm
    below it looking down (-z), its image's up towards +x.
    """
    hx, _, hz = (float(v) for v in hull_half_extents)
    return {'front': ((hx + 0.01, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
            'floor': ((0.0, 0.0, -(hz + 0.01)), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0))}


def cone_directions(axis, ray_count, fov):
    """``ray_count`` unit ray directions inside a cone of full angle ``fov`` [rad] about ``axis``.

    Ray 0 is the axis; the others follow a golden-angle spiral, uniform in solid angle.
    Returns (ray_count, 3) float64.
    """
    axis = np.asarray(axis, dtype=np.float64)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    out = np.empty((ray_count, 3))
    out[0] = axis
    cos_max = math.cos(fov / 2)
    golden = math.pi * (3.0 - math.sqrt(5.0))
    for i in range(1, ray_count):
        cos_t = 1.0 - (1.0 - cos_max) * i / max(ray_count - 1, 1)
        sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
        phi = golden * i
        out[i] = cos_t * axis + sin_t * (math.cos(phi) * u + math.sin(phi) * v)
    return out


class RangerArray:
    """The ten rangers of one vehicle: preallocated ray buffers, one ``rayTestBatch`` per read."""

    def __init__(self, pb, cid, hull_half_extents, ray_count, fov, max_range):
        """Precompute the rays in base_link; ``fov`` full cone angle [rad], ``max_range`` [m]."""
        if ray_count < 1:
            raise ValueError(f'ray_count={ray_count} must be >= 1')
        self._pb = pb
        self._cid = cid
        self.max_range = float(max_range)
        self.fov = float(fov)
        self.ray_count = int(ray_count)
        axes = ranger_axes()
        origins = ranger_origins(hull_half_extents)
        self.origins = origins
        """Ranger origins [m, base_link], (10, 3)."""
        n = RANGER_COUNT * ray_count
        self._origins_b = np.repeat(origins, ray_count, axis=0)          # (n, 3)
        self._rays_b = np.vstack([cone_directions(a, ray_count, fov) for a in axes]) * max_range
        self._from = np.empty((n, 3))
        self._to = np.empty((n, 3))
        self._n = n
        self.ranges = np.full(RANGER_COUNT, np.inf, dtype=np.float32)
        """Last reading [m], (10,) float32, +inf = no hit (owned by the array, overwritten)."""
        self.hit_ids = np.full(RANGER_COUNT, -1, dtype=np.int64)
        """Body id of the nearest hit of each ranger, -1 for none."""

    def read(self, position, rotation):
        """Cast all rays from pose (``position`` (3,) [m, world], ``rotation`` (3, 3) body->world).

        Returns a new (10,) float32 array of ranges [m] (+inf where nothing is within range).
        """
        np.matmul(self._origins_b, rotation.T, out=self._from)
        self._from += position
        np.matmul(self._rays_b, rotation.T, out=self._to)
        self._to += self._from
        hits = self._pb.rayTestBatch(self._from, self._to, numThreads=1,
                                     collisionFilterMask=RAY_MASK, physicsClientId=self._cid)
        frac = np.fromiter((h[2] for h in hits), dtype=np.float64, count=self._n)
        ids = np.fromiter((h[0] for h in hits), dtype=np.int64, count=self._n)
        frac[ids < 0] = np.inf
        frac = frac.reshape(RANGER_COUNT, self.ray_count)
        best = frac.argmin(axis=1)
        nearest = frac[np.arange(RANGER_COUNT), best]
        self.hit_ids[:] = ids.reshape(RANGER_COUNT, self.ray_count)[np.arange(RANGER_COUNT), best]
        self.hit_ids[~np.isfinite(nearest)] = -1
        out = (nearest * self.max_range).astype(np.float32)
        self.ranges[:] = out
        return out


class Camera:
    """One body-fixed pinhole camera rendered with PyBullet's ER_TINY_RENDERER (CPU)."""

    def __init__(self, pb, cid, offset, forward, up, size, fov_deg, near=0.02, far=20.0):
        """Mount at ``offset`` [m, base_link] looking along ``forward`` with ``up`` (base_link).

        ``size`` [px] square image; ``fov_deg`` vertical field of view [deg].
        """
        self._pb = pb
        self._cid = cid
        self.size = int(size)
        self.fov_deg = float(fov_deg)
        self._offset = np.asarray(offset, dtype=np.float64)
        self._forward = np.asarray(forward, dtype=np.float64)
        self._up = np.asarray(up, dtype=np.float64)
        self._proj = pb.computeProjectionMatrixFOV(fov_deg, 1.0, near, far)
        self.focal_px = self.size / 2 / math.tan(math.radians(fov_deg) / 2)
        """Focal length [px] (same in x and y), for camera_info."""

    def render(self, position, rotation):
        """Render from the vehicle pose; returns a new (size, size, 3) uint8 rgb8 array."""
        eye = position + rotation @ self._offset
        look = eye + rotation @ self._forward
        up = rotation @ self._up
        view = self._pb.computeViewMatrix(eye.tolist(), look.tolist(), up.tolist())
        _, _, rgba, _, _ = self._pb.getCameraImage(
            self.size, self.size, view, self._proj, renderer=self._pb.ER_TINY_RENDERER,
            flags=self._pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self._cid)
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(self.size, self.size, 4)
        return np.ascontiguousarray(rgba[:, :, :3])
