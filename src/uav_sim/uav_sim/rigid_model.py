"""The sim's airframe dynamics without PyBullet, vectorised over a batch of vehicles (numpy).

What :class:`uav_sim.world.World` integrates, for N vehicles at once: a rigid body with the
airframe's mass and principal inertia, gravity, per rotor the thrust of thesis eq. 4.1 along
body +z and the reaction torque about body +z, no damping, the command held for the control
period and ``physics_hz / control_hz`` semi-implicit Euler substeps (velocities first, then
positions; the orientation turned by the world-frame angular velocity, gyroscopic term
included). Motor lag and command delay (off by default in the world) are not modelled, nor
contacts: the model flies through floors and obstacles, so a caller checks heights and limits
itself. Meant for planning and search (thousands of candidate command sequences in the time one
PyBullet world flies a few), not as a second simulator: in free flight it agrees with the world
to rounding (src/uav_sim/test/test_sim_rigid_model.py), and it knows nothing of contacts
(:class:`StaticObstacles` tests positions against a scene's bodies instead).

State arrays, batch first, world ENU unless said: ``position`` (N, 3) [m], ``quaternion``
(N, 4) x, y, z, w (PyBullet's order), ``velocity`` (N, 3) [m/s, world; ``StepState`` holds it
in base_link], ``rates`` (N, 3) body rates [rad/s, base_link FLU] (as ``StepState``).
Pure numpy, no rclpy.
"""
from dataclasses import dataclass

import numpy as np

from uav_common.convert import quat_to_matrix
from uav_sim.airframe import GRAVITY, PWM_MAX, PWM_MIN


@dataclass
class BatchState:
    """N vehicles' rigid-body state (see the module docstring for frames and units)."""

    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    rates: np.ndarray

    @classmethod
    def of(cls, step_state, n=1):
        """N copies of one ``StepState`` (its linear velocity is in base_link: turned to world)."""
        def rep(a):
            return np.repeat(np.asarray(a, dtype=np.float64)[None], n, axis=0)
        velocity = quat_to_matrix(step_state.orientation) @ np.asarray(
            step_state.linear_velocity, dtype=np.float64)
        return cls(rep(step_state.position), rep(step_state.orientation), rep(velocity),
                   rep(step_state.angular_velocity))

    @classmethod
    def stack(cls, step_states):
        """One vehicle per ``StepState`` of ``step_states``, in order."""
        ones = [cls.of(s) for s in step_states]
        return cls(*(np.concatenate([getattr(o, f) for o in ones])
                     for f in ('position', 'quaternion', 'velocity', 'rates')))

    def take(self, index):
        """Return the vehicles at ``index`` (an integer array or a boolean mask) as a new state."""
        return BatchState(self.position[index], self.quaternion[index], self.velocity[index],
                          self.rates[index])


def rotation_matrices(quaternion):
    """Body-to-world rotation matrices (N, 3, 3) of unit quaternions (N, 4) x, y, z, w."""
    x, y, z, w = (quaternion[:, i] for i in range(4))
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return np.stack([
        np.stack([1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)], axis=-1),
        np.stack([2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)], axis=-1),
        np.stack([2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)], axis=-1)], axis=1)


class RigidModel:
    """Steps :class:`BatchState` one control period at a time (see the module docstring)."""

    def __init__(self, airframe, physics_hz=240, control_hz=20):
        if physics_hz % control_hz:
            raise ValueError(f'physics_hz {physics_hz} is not a multiple of control_hz '
                             f'{control_hz}')
        self.airframe = airframe
        self.substeps = physics_hz // control_hz
        self.dt = 1.0 / control_hz
        self._h = 1.0 / physics_hz
        rp = airframe.rotor_positions
        # body torque per unit thrust of each rotor: r_i x (0, 0, 1) = (y_i, -x_i, 0)
        self._moment = np.stack([rp[:, 1], -rp[:, 0]], axis=1)          # (4, 2)
        self._yaw = airframe.yaw_torque_coeff * np.asarray(airframe.yaw_signs, dtype=np.float64)
        self._inertia = np.asarray(airframe.inertia, dtype=np.float64)
        self._mass = float(airframe.mass)

    def wrench(self, pwm):
        """Total thrust (N,) [N] and body torque (N, 3) [N m] of PWM commands (N, 4) [%]."""
        pwm = np.clip(np.asarray(pwm, dtype=np.float64), PWM_MIN, PWM_MAX)
        thrust = self.airframe.thrust(pwm)                                 # (N, 4)
        torque = np.concatenate([thrust @ self._moment, (pwm @ self._yaw)[:, None]], axis=1)
        return thrust.sum(axis=1), torque

    def step(self, state, pwm):
        """Advance ``state`` in place by one control period under ``pwm`` (N, 4); returns it."""
        total, torque = self.wrench(pwm)
        h, inertia, mass = self._h, self._inertia, self._mass
        p, q, v, w = state.position, state.quaternion, state.velocity, state.rates
        for _ in range(self.substeps):
            rot = rotation_matrices(q)
            v += h * (rot[:, :, 2] * (total / mass)[:, None])
            v[:, 2] -= h * GRAVITY
            w += h * (torque - np.cross(w, w * inertia)) / inertia
            p += h * v
            q[:] = _turn(q, np.einsum('nij,nj->ni', rot, w) * h)
        return state


def _turn(q, angle):
    """Turn quaternions (N, 4) x, y, z, w by world-frame rotation vectors ``angle`` (N, 3)."""
    theta = np.linalg.norm(angle, axis=1)
    half = 0.5 * theta
    small = theta < 1e-12
    scale = np.where(small, 0.5, np.sin(half) / np.where(small, 1.0, theta))
    dx, dy, dz = (angle[:, i] * scale for i in range(3))
    dw = np.cos(half)
    x, y, z, w = (q[:, i] for i in range(4))
    out = np.stack([dw * x + dx * w + dy * z - dz * y,
                    dw * y - dx * z + dy * w + dz * x,
                    dw * z + dx * y - dy * x + dz * w,
                    dw * w - dx * x - dy * y - dz * z], axis=1)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


class StaticObstacles:
    """A scene's static bodies as shapes to test batches of positions against (no PyBullet).

    Boxes, cylinders (axis along their local z) and spheres in their own posed frames, each
    grown by ``clearance`` [m] (a vehicle's hull radius: a conservative test); planes give the
    floor height (the highest plane top, 0 without one). People are not static and not in it.
    """

    def __init__(self, scene, clearance):
        from uav_common.convert import rpy_to_quat
        self.clearance = float(clearance)
        self.floor = 0.0
        self._shapes = []
        planes = [b for b in scene.bodies if b.shape == 'plane']
        if planes:
            self.floor = max(b.position[2] + b.size[2] for b in planes)
        for body in scene.bodies:
            if body.shape == 'plane':
                continue
            rot = np.asarray(quat_to_matrix(rpy_to_quat(body.rpy)), dtype=np.float64)
            self._shapes.append((body.shape, np.asarray(body.position, dtype=np.float64), rot,
                                 np.asarray(body.size, dtype=np.float64), body.name))

    def hits(self, position):
        """(N,) bool: which positions (N, 3) lie within ``clearance`` of a static body."""
        out = np.zeros(len(position), dtype=bool)
        c = self.clearance
        for shape, centre, rot, size, _ in self._shapes:
            local = (position - centre) @ rot          # world -> body frame: R^T (p - c)
            if shape == 'box':
                out |= (np.abs(local) <= size + c).all(axis=1)
            elif shape == 'cylinder':
                out |= ((np.hypot(local[:, 0], local[:, 1]) <= size[0] + c)
                        & (np.abs(local[:, 2]) <= size[1] / 2 + c))
            else:                                      # sphere
                out |= np.linalg.norm(local, axis=1) <= size[0] + c
        return out


class StaticRangers:
    """The rangers' rays cast against a scene's static bodies analytically, for N poses at once.

    The same rays as :class:`uav_sim.sensors.RangerArray` (each ranger's cone, its nearest hit
    or +inf) against the floor planes, boxes, cylinders and spheres of ``scene`` (and its
    people's capsules where :meth:`read` is told where they stand), in numpy instead of
    PyBullet's ``rayTestBatch`` (which costs ~0.2 ms per vehicle): a planner's readings of
    states that the world never visits. A ray that starts inside a body does not see it (as
    PyBullet's); rays that graze a surface within ~1 mm may differ from PyBullet's, whose thin
    rods are hit ~1 mm outside their radius.
    """

    def __init__(self, scene, hull_half_extents, ray_count, fov, max_range):
        from uav_common.convert import rpy_to_quat
        from uav_sim.sensors import cone_directions, ranger_axes, ranger_origins, RANGER_COUNT
        self.max_range = float(max_range)
        self.ray_count = int(ray_count)
        self._count = RANGER_COUNT
        self._origins = np.repeat(ranger_origins(hull_half_extents), ray_count, axis=0)
        self._rays = np.vstack([cone_directions(a, ray_count, fov)
                                for a in ranger_axes()]) * self.max_range       # (R, 3)
        self._planes = [b.position[2] + b.size[2] for b in scene.bodies if b.shape == 'plane']
        reach = self.max_range + float(np.linalg.norm(self._origins, axis=1).max())
        self._shapes = []
        for b in scene.bodies:
            if b.shape == 'plane':
                continue
            size = np.asarray(b.size, dtype=np.float64)
            bound = {'box': np.linalg.norm(size), 'cylinder': np.hypot(size[0], size[1] / 2),
                     'sphere': size[0]}[b.shape]
            self._shapes.append((b.shape, np.asarray(b.position, dtype=np.float64),
                                 np.asarray(quat_to_matrix(rpy_to_quat(b.rpy)),
                                            dtype=np.float64), size, bound + reach))
        self._people = [(p.radius, p.height) for p in scene.people]

    def read(self, position, rotation, people=None):
        """Return the ranges (N, 10) float32 [m] (+inf: nothing within range) of N poses.

        ``position`` (N, 3) [m, world], ``rotation`` (N, 3, 3) body -> world; ``people``
        (N, P, 2) [m], where each of the scene's P people stands for each pose (their
        capsules, feet on z = 0, as the world places them), or None: not seen.
        """
        position = np.asarray(position, dtype=np.float64)
        start = np.einsum('nij,rj->nri', rotation, self._origins) + position[:, None]
        ray = np.einsum('nij,rj->nri', rotation, self._rays)                    # (N, R, 3)
        best = np.full(start.shape[:2], np.inf)
        with np.errstate(divide='ignore', invalid='ignore'):
            for top in self._planes:
                t = (top - start[..., 2]) / ray[..., 2]
                best = np.where((ray[..., 2] < 0) & (t >= 0) & (t <= 1), np.minimum(best, t),
                                best)
            for shape, centre, rot, size, reach in self._shapes:
                near = np.flatnonzero(np.linalg.norm(position - centre, axis=1) <= reach)
                if not len(near):
                    continue
                s = (start[near] - centre) @ rot                               # body frame
                d = ray[near] @ rot
                if shape == 'box':
                    t = _slab(s, d, size)
                elif shape == 'cylinder':
                    t = _cylinder(s, d, size[0], size[1] / 2)
                else:
                    t = _sphere(s, d, size[0])
                best[near] = np.minimum(best[near], t)
            if people is not None:
                people = np.asarray(people, dtype=np.float64)
                if people.shape != (len(position), len(self._people), 2):
                    raise ValueError(f'people: shape {people.shape}, want '
                                     f'({len(position)}, {len(self._people)}, 2)')
                for k, (radius, height) in enumerate(self._people):
                    # a capsule: its cylinder between the caps' centres and the two caps
                    s = start.copy()
                    s[..., :2] -= people[:, None, k]
                    t = _cylinder(s - [0.0, 0.0, height / 2], ray, radius,
                                  height / 2 - radius)
                    for z in (radius, height - radius):
                        t = np.minimum(t, _sphere(s - [0.0, 0.0, z], ray, radius))
                    best = np.minimum(best, t)
        nearest = best.reshape(len(position), self._count, self.ray_count).min(axis=2)
        return (nearest * self.max_range).astype(np.float32)


def _slab(s, d, half):
    """Entry fraction in [0, 1] of rays s + t d into a centred box (inf: none)."""
    inv = 1.0 / d
    t1, t2 = (-half - s) * inv, (half - s) * inv
    lo = np.nanmax(np.minimum(t1, t2), axis=-1)
    hi = np.nanmin(np.maximum(t1, t2), axis=-1)
    # a ray parallel to a slab and outside it: (±half - s) / 0 gives +-inf of one sign
    parallel_out = ((d == 0) & (np.abs(s) > half)).any(axis=-1)
    hit = (lo <= hi) & (lo >= 0) & (lo <= 1) & ~parallel_out     # from inside: no hit
    return np.where(hit, lo, np.inf)


def _cylinder(s, d, radius, half_len):
    """Entry fraction of rays into a capped cylinder along local z (inf: none)."""
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = 2 * (s[..., 0] * d[..., 0] + s[..., 1] * d[..., 1])
    c = s[..., 0] ** 2 + s[..., 1] ** 2 - radius ** 2
    disc = b * b - 4 * a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    t_side = (-b - root) / (2 * a)
    z = s[..., 2] + t_side * d[..., 2]
    side = np.where((disc >= 0) & (a > 0) & (t_side >= 0) & (t_side <= 1)
                    & (np.abs(z) <= half_len), t_side, np.inf)
    out = side
    for cap in (half_len, -half_len):
        t = (cap - s[..., 2]) / d[..., 2]
        x, y = s[..., 0] + t * d[..., 0], s[..., 1] + t * d[..., 1]
        out = np.minimum(out, np.where((t >= 0) & (t <= 1) & (x * x + y * y <= radius ** 2),
                                       t, np.inf))
    inside = (c <= 0) & (np.abs(s[..., 2]) <= half_len)          # from inside: no hit
    return np.where(inside, np.inf, out)


def _sphere(s, d, radius):
    """Entry fraction of rays into a centred sphere (inf: none)."""
    a = (d * d).sum(-1)
    b = 2 * (s * d).sum(-1)
    c = (s * s).sum(-1) - radius ** 2
    disc = b * b - 4 * a * c
    t = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a)
    return np.where((disc >= 0) & (t >= 0) & (t <= 1) & (c > 0), t, np.inf)
