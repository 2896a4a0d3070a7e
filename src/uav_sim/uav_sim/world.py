"""The PyBullet quadrotor world: one vehicle in a scene, stepped one control period at a time.

One :class:`World` owns one PyBullet client in DIRECT mode (its own ``physicsClientId``, so
several worlds in one process never interfere). PyBullet's fixed time step is
``1 / physics_hz`` and it is stepped manually, ``physics_hz / control_hz`` substeps per
:meth:`World.step`; the command is held for the whole control period.

Dynamics: per rotor the thrust of thesis eq. 4.1 along body +z, at the rotor position, and the
reaction torque ``yaw_signs[i] * yaw_torque_coeff * pwm_i`` about body +z. The four forces are
applied as their resultant (total thrust at the centre of mass plus the moment
``sum r_i x F_i``, which is where roll and pitch torques come from): for a rigid body this is
exactly the same as four point forces, with two PyBullet calls per substep instead of five.
PyBullet's default linear/angular damping (0.04) is switched off (the thesis model has none).

Frames: ``world`` ENU, ``base_link`` FLU (REP 103). Positive roll lifts the left side (motors 1
and 4 up), positive pitch lowers the nose (motors 3 and 4 up), motors 1 and 3 up yaw clockwise
seen from above (negative yaw rate), as ``uav_msgs/MotorCommand`` documents.

Sim time is kept in integer nanoseconds, monotonic across episodes: every reset continues one
control period after the last step, so stamps never repeat. Pure Python, no rclpy.
"""
from dataclasses import dataclass
import math

import numpy as np
import pybullet as pb

from uav_common.state import StepState
from uav_sim.airframe import GRAVITY, load_airframe, PWM_MAX, PWM_MIN
from uav_sim.sampler import sample_pose, sample_target, SAMPLERS
from uav_sim.scene import ArenaBounds, build_scene, load_scene
from uav_sim.sensors import Camera, camera_mounts, RangerArray, VEHICLE_GROUP

__all__ = ['ArenaBounds', 'InvalidCommand', 'StartState', 'World', 'WorldConfig']

_NS = 1_000_000_000


class InvalidCommand(ValueError):
    """A motor command the world refuses (NaN or inf); the message names the motor."""


@dataclass(frozen=True)
class WorldConfig:
    """Configuration of a :class:`World` (built once from ROS parameters or code)."""

    scenario: str = 'SC0'
    """Scenario: 'SC0'..'SC3', or a path to a scene YAML."""
    airframe: str = 'thesis'
    """Airframe: 'thesis', 'ardrone2', or a path to an airframe YAML."""
    physics_hz: int = 240
    """Physics rate [Hz]; a multiple of control_hz."""
    control_hz: int = 20
    """Control rate [Hz] (thesis: one action every 0.05 s); divides 1e9 ns and physics_hz."""
    camera_hz: int = 20
    """Camera render rate [Hz]; divides control_hz (images are held between renders)."""
    rangers: bool = True
    """Compute the ten ultrasonic rangers (else they read +inf)."""
    cameras: bool = False
    """Render the front and floor cameras (else the images are None)."""
    ray_count: int = 16
    """Rays per ranger cone (thesis: 500 random rays; fewer fixed rays for speed)."""
    ranger_fov: float = 0.5236
    """Full cone angle of each ranger [rad] (30 deg; the thesis gives none)."""
    ranger_max_range: float = 3.0
    """Ranger maximum range [m] (thesis 4.6.3)."""
    image_size: int = 64
    """Camera image width = height [px] (thesis 64x64)."""
    camera_fov_deg: float = 60.0
    """Vertical field of view of both cameras [deg] (the thesis gives none)."""
    sampler: str = 'discretized_uniform'
    """Start-state sampler: 'discretized_uniform', 'uniform' or 'fixed'."""
    imu_noise_std: float = 0.0
    """Std of white noise added to IMU rates [rad/s] and specific force [m/s^2]."""
    motor_lag: bool = False
    """First-order motor lag with the airframe's time constant (off in the thesis)."""
    command_delay_s: float = 0.0
    """Actuation delay [s]: a step's command acts this long after the step starts, the previous
    command until then (transport + ESC delay of real hardware; 0 in the thesis). Rounded to
    whole physics substeps; must be shorter than one control period."""

    def __post_init__(self):
        """Check rates, divisibility and ranges; raise ValueError naming the numbers."""
        for key in ('physics_hz', 'control_hz', 'camera_hz', 'ray_count', 'image_size'):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f'WorldConfig.{key}={value!r} must be a positive integer')
        if self.physics_hz % self.control_hz:
            raise ValueError(f'physics_hz={self.physics_hz} is not a multiple of '
                             f'control_hz={self.control_hz}')
        if _NS % self.control_hz:
            raise ValueError(f'control_hz={self.control_hz} must divide 1e9 (integer ns period)')
        if self.control_hz % self.camera_hz:
            raise ValueError(f'control_hz={self.control_hz} is not a multiple of '
                             f'camera_hz={self.camera_hz}')
        if self.sampler not in SAMPLERS:
            raise ValueError(f'sampler={self.sampler!r} not one of {SAMPLERS}')
        if not (0 < self.ranger_fov < math.pi):
            raise ValueError(f'ranger_fov={self.ranger_fov} must be in (0, pi) rad')
        if not (self.ranger_max_range > 0):
            raise ValueError(f'ranger_max_range={self.ranger_max_range} must be > 0')
        if not (0 < self.camera_fov_deg < 180):
            raise ValueError(f'camera_fov_deg={self.camera_fov_deg} must be in (0, 180)')
        if not (self.imu_noise_std >= 0):
            raise ValueError(f'imu_noise_std={self.imu_noise_std} must be >= 0')
        if not (0 <= self.command_delay_s < 1.0 / self.control_hz):
            raise ValueError(f'command_delay_s={self.command_delay_s} must be in [0, '
                             f'{1.0 / self.control_hz}) s (one control period)')


@dataclass(frozen=True)
class StartState:
    """An episode's initial state."""

    position: np.ndarray
    """Position [m, world ENU], (3,)."""
    rpy: np.ndarray = (0.0, 0.0, 0.0)
    """Roll, pitch, yaw [rad], (3,) (extrinsic x-y-z, PyBullet's Euler convention)."""
    linear_velocity: np.ndarray = (0.0, 0.0, 0.0)
    """Linear velocity [m/s, world ENU], (3,)."""
    angular_velocity: np.ndarray = (0.0, 0.0, 0.0)
    """Body rates [rad/s, base_link FLU], (3,)."""


def _finite3(value, name):
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f'{name}={value!r} must be 3 finite numbers')
    return arr


class World:
    """One quadrotor in one scene (see the module docstring for frames and dynamics)."""

    def __init__(self, config=None, seed=None):
        """Connect a DIRECT PyBullet client, load airframe and scene. Call :meth:`reset` next.

        ``seed``: seeds the world's two ``np.random.Generator`` streams (episodes: samplers,
        targets, people; and IMU noise); None draws fresh entropy.
        """
        self.config = config if config is not None else WorldConfig()
        cfg = self.config
        self.airframe = load_airframe(cfg.airframe)
        self.substeps = cfg.physics_hz // cfg.control_hz
        self.dt = 1.0 / cfg.control_hz
        """Control period [s]."""
        self.dt_ns = _NS // cfg.control_hz
        self._dt_phys = 1.0 / cfg.physics_hz
        self._camera_every = cfg.control_hz // cfg.camera_hz
        self._seed(seed)
        af = self.airframe
        rp = af.rotor_positions
        # body moment per unit thrust of each rotor: r_i x (0, 0, 1) = (y_i, -x_i, 0)
        self._moment = np.stack([rp[:, 1], -rp[:, 0]])                      # (2, 4)
        self._yaw = af.yaw_torque_coeff * np.asarray(af.yaw_signs, dtype=np.float64)
        self._moment_rows = (tuple(self._moment[0].tolist()), tuple(self._moment[1].tolist()))
        self._yaw_rows = tuple(self._yaw.tolist())
        tau = af.motor_time_constant
        lag = cfg.motor_lag and tau > 0
        self._lag_alpha = (1.0 - math.exp(-self._dt_phys / tau)) if lag else 1.0
        self._delay_substeps = int(round(cfg.command_delay_s * cfg.physics_hz))
        self._gravity = np.array([0.0, 0.0, -GRAVITY])
        self._cid = pb.connect(pb.DIRECT)
        if self._cid < 0:
            raise RuntimeError('pybullet.connect(DIRECT) failed')
        self._scene = None
        self._time_ns = 0
        self._episode = 0
        self._step = 0
        self._started = False
        self.clipped_commands = 0
        """Finite PWM values clipped to [0, 100] since the world was created."""
        self._load(cfg.scenario)

    # ------------------------------------------------------------------ setup
    def _seed(self, seed):
        # two independent streams: episodes (starts, targets, people) and IMU noise, so that
        # switching noise on does not change which starts are drawn
        episodes, noise = np.random.SeedSequence(seed).spawn(2)
        self._rng = np.random.default_rng(episodes)
        self._noise_rng = np.random.default_rng(noise)

    def _load(self, scenario):
        cid = self._cid
        scene = load_scene(scenario)
        pb.resetSimulation(physicsClientId=cid)
        pb.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=cid)
        pb.setTimeStep(self._dt_phys, physicsClientId=cid)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=cid)
        self._names, self._people = build_scene(scene, pb, cid)
        self._phases = [0.0] * len(self._people)      # drawn at each reset
        self._base_tops = {}
        for uid, name in self._names.items():
            if name in scene.target_bases:
                spec = next(b for b in scene.bodies if b.name == name)
                top = pb.getAABB(uid, physicsClientId=cid)[1][2]
                self._base_tops[name] = (spec.position[0], spec.position[1], top)
        af = self.airframe
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=list(af.hull_half_extents),
                                      physicsClientId=cid)
        # no visual shape: the vehicle never shows in its own cameras
        self._body = pb.createMultiBody(af.mass, col, -1, [0.0, 0.0, 1.0],
                                        physicsClientId=cid)
        pb.changeDynamics(self._body, -1, localInertiaDiagonal=list(af.inertia),
                          linearDamping=0.0, angularDamping=0.0, physicsClientId=cid)
        # own filter group (still colliding with everything) so the rangers' rays skip it
        pb.setCollisionFilterGroupMask(self._body, -1, VEHICLE_GROUP, 0xFFFF,
                                       physicsClientId=cid)
        self._scene = scene
        self.scenario = scene.name
        """Name of the loaded scenario."""
        self.arena = scene.flight_limit
        """Flight limit of the loaded scene, :class:`ArenaBounds` [m, world]."""
        cfg = self.config
        self._rangers = (RangerArray(pb, cid, af.hull_half_extents, cfg.ray_count,
                                     cfg.ranger_fov, cfg.ranger_max_range)
                         if cfg.rangers else None)
        if cfg.cameras:
            mounts = camera_mounts(af.hull_half_extents)
            self._front, self._floor = (Camera(pb, cid, *mounts[k], cfg.image_size,
                                               cfg.camera_fov_deg) for k in ('front', 'floor'))
        else:
            self._front = self._floor = None

    @property
    def scene(self):
        """The loaded :class:`uav_sim.scene.Scene`."""
        return self._scene

    @property
    def body_names(self):
        """Map PyBullet body id -> scene body name (static bodies and people)."""
        return dict(self._names)

    @property
    def cameras(self):
        """(front, floor) :class:`uav_sim.sensors.Camera`, or (None, None) when off."""
        return self._front, self._floor

    @property
    def rangers(self):
        """The :class:`uav_sim.sensors.RangerArray`, or None when off."""
        return self._rangers

    @property
    def vehicle_id(self):
        """Body id of the vehicle in its PyBullet client (for tests and tools)."""
        return self._body

    @property
    def client_id(self):
        """Physics client id of this world's PyBullet connection (for tests and tools)."""
        return self._cid

    @property
    def time_ns(self):
        """Sim time of the last observation [ns]."""
        return self._time_ns

    # ------------------------------------------------------------------ episodes
    def _overlaps(self, margin=0.05):
        for uid in self._names:
            if pb.getClosestPoints(self._body, uid, margin, physicsClientId=self._cid):
                return True
        return False

    def _place(self, position, rpy, lin_vel, ang_vel_body):
        quat = pb.getQuaternionFromEuler(rpy.tolist())
        pb.resetBasePositionAndOrientation(self._body, position.tolist(), quat,
                                           physicsClientId=self._cid)
        rot = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
        pb.resetBaseVelocity(self._body, lin_vel.tolist(), (rot @ ang_vel_body).tolist(),
                             physicsClientId=self._cid)

    @property
    def people_phases(self):
        """Each person's arc length at step 0 of this episode [m] (drawn at reset), a tuple.

        A person walks ``PersonPath(spec).xy(phase + spec.speed * t)`` at sim time ``t`` [s]
        since the reset (what :meth:`people_poses` places).
        """
        return tuple(self._phases)

    def people_poses(self):
        """Where each walking person is now: ``[(PersonSpec, x [m], y [m], heading [rad])]``."""
        t = self._step * self.dt
        return [(spec, *path.at(phase + spec.speed * t))
                for (_, spec, path), phase in zip(self._people, self._phases)]

    def _move_people(self):
        for (uid, _, _), (spec, x, y, heading) in zip(self._people, self.people_poses()):
            pb.resetBasePositionAndOrientation(
                uid, (x, y, spec.height / 2), pb.getQuaternionFromEuler((0.0, 0.0, heading)),
                physicsClientId=self._cid)

    def reset(self, seed=None, scenario=None, start=None, target=None):
        """Start a new episode; returns the first observation (step 0) as a StepState.

        ``seed``: reseed the world's RNG first (0 is a valid seed); None continues its stream.
        ``scenario``: load another scene ('SC0'..'SC3' or a YAML path); None keeps the current.
        ``start``: a :class:`StartState`, or None to draw one with the configured sampler
        (redrawn while it would overlap an obstacle). ``target`` (3,) [m, world], or None for
        the scene's target (SC0 fixed, else above a base drawn by the RNG).
        RNG draw order: people phases, start, target. The people are placed at their step-0
        poses before the start is drawn, so a drawn start never overlaps a person and an
        episode's draws depend on its seed alone, not on where the previous episode ended
        (scenes without people draw no phases: their episodes are those of the order
        start, target).
        """
        if seed is not None:
            self._seed(seed)
        if scenario is not None and scenario != self.scenario:
            self._load(scenario)
        self._phases = [self._rng.uniform(0.0, path.length) for _, _, path in self._people]
        self._step = 0
        self._move_people()
        zero = np.zeros(3)
        if start is not None:
            position = _finite3(start.position, 'start.position')
            rpy = _finite3(start.rpy, 'start.rpy')
            lin = _finite3(start.linear_velocity, 'start.linear_velocity')
            ang = _finite3(start.angular_velocity, 'start.angular_velocity')
            self._place(position, rpy, lin, ang)
        else:
            lin = ang = zero
            for _ in range(1000):
                position, rpy = sample_pose(self._scene, self.config.sampler, self._rng)
                self._place(position, rpy, zero, zero)
                if not self._overlaps() or self.config.sampler == 'fixed':
                    break
            else:
                raise RuntimeError(f'{self._scene.source}: no start without overlap in 1000 '
                                   f'draws of {self.config.sampler}')
        drawn = sample_target(self._scene, self._base_tops, self.config.sampler, self._rng)
        self._target = drawn if target is None else _finite3(target, 'target')
        self._episode += 1
        self._time_ns = self._time_ns + self.dt_ns
        self._pwm = np.zeros(4, dtype=np.float64)
        self._pwm_eff = np.zeros(4, dtype=np.float64)
        self._last_cmd = np.zeros(4, dtype=np.float32)
        self._v_prev = np.asarray(lin, dtype=np.float64).copy()
        self._image_front = self._image_floor = None
        self._started = True
        self._collision = ''
        return self._observe(fresh=True)

    # ------------------------------------------------------------------ stepping
    def _check(self, pwm):
        arr = np.asarray(pwm, dtype=np.float64)
        if arr.shape != (4,):
            raise InvalidCommand(f'command must have shape (4,), got {arr.shape}')
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InvalidCommand(f'motor {i + 1} command {arr[i]} is not finite; '
                                 f'world not advanced')
        clipped = np.clip(arr, PWM_MIN, PWM_MAX)
        self.clipped_commands += int(np.count_nonzero(clipped != arr))
        return clipped

    def _wrench(self, pwm):
        # plain floats: four terms, cheaper than numpy calls (this runs per substep with lag)
        a2, a1, a0 = self.airframe.thrust_coeffs
        t = [(a2 * p + a1) * p + a0 for p in pwm.tolist()]
        (y1, y2, y3, y4), (nx1, nx2, nx3, nx4) = self._moment_rows
        c1, c2, c3, c4 = self._yaw_rows
        p1, p2, p3, p4 = pwm.tolist()
        torque = (y1 * t[0] + y2 * t[1] + y3 * t[2] + y4 * t[3],
                  nx1 * t[0] + nx2 * t[1] + nx3 * t[2] + nx4 * t[3],
                  c1 * p1 + c2 * p2 + c3 * p3 + c4 * p4)
        return (0.0, 0.0, t[0] + t[1] + t[2] + t[3]), torque

    def step(self, pwm):
        """Apply PWM (4,) [%] for one control period; returns the StepState at t + dt.

        Raises :class:`InvalidCommand` (a ValueError naming the motor) on NaN/inf, without
        advancing; finite values outside [0, 100] are clipped and counted.
        """
        if not self._started:
            raise RuntimeError('World.step() before World.reset()')
        pwm = self._check(pwm)
        cid, body = self._cid, self._body
        apply_f, apply_t = pb.applyExternalForce, pb.applyExternalTorque
        step_sim = pb.stepSimulation
        link, origin = pb.LINK_FRAME, (0.0, 0.0, 0.0)
        contacts = pb.getContactPoints
        collision = ''
        lagged = self._lag_alpha < 1.0
        delay = self._delay_substeps
        prev = self._pwm
        if not lagged:
            force, torque = self._wrench(prev if delay else pwm)
        last = self.substeps - 1
        for k in range(self.substeps):
            held = prev if k < delay else pwm      # the delayed command acts from substep delay
            if lagged:
                self._pwm_eff += self._lag_alpha * (held - self._pwm_eff)
                force, torque = self._wrench(self._pwm_eff)
            elif delay and k == delay:
                force, torque = self._wrench(pwm)
            apply_f(body, -1, force, origin, link, physicsClientId=cid)
            apply_t(body, -1, torque, link, physicsClientId=cid)
            if k == last:
                self._v_prev = np.array(pb.getBaseVelocity(body, physicsClientId=cid)[0])
            step_sim(physicsClientId=cid)
            if not collision:
                for c in contacts(bodyA=body, physicsClientId=cid):
                    if c[8] <= 0.0:
                        collision = self._names.get(c[2], f'body_{c[2]}')
                        break
        self._pwm = pwm
        self._last_cmd = pwm.astype(np.float32)
        self._step += 1
        self._time_ns += self.dt_ns
        self._collision = collision
        if self._people:
            self._move_people()
        return self._observe(fresh=False)

    # ------------------------------------------------------------------ sensing
    def _observe(self, fresh):
        cid, body, cfg = self._cid, self._body, self.config
        pos, quat = pb.getBasePositionAndOrientation(body, physicsClientId=cid)
        v_w, w_w = pb.getBaseVelocity(body, physicsClientId=cid)
        position = np.array(pos)
        rot = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
        v_w = np.array(v_w)
        lin_b = rot.T @ v_w
        ang_b = rot.T @ np.array(w_w)
        if fresh:
            accel_w = np.zeros(3)      # at reset the vehicle has not moved yet: no acceleration
        else:
            accel_w = (v_w - self._v_prev) / self._dt_phys
        specific = rot.T @ (accel_w - self._gravity)
        if cfg.imu_noise_std > 0:
            ang_imu = ang_b + self._noise_rng.normal(0.0, cfg.imu_noise_std, 3)
            specific = specific + self._noise_rng.normal(0.0, cfg.imu_noise_std, 3)
        else:
            ang_imu = ang_b
        if self._rangers is not None:
            ranges = self._rangers.read(position, rot)
        else:
            ranges = np.full(10, np.inf, dtype=np.float32)
        if self._front is not None and (fresh or self._step % self._camera_every == 0):
            self._image_front = self._front.render(position, rot)
            self._image_floor = self._floor.render(position, rot)
            self._image_front.setflags(write=False)
            self._image_floor.setflags(write=False)
        # float32-representable, as in VehicleStatus, so a message round trip is exact
        distance = float(np.float32(np.linalg.norm(self._target - position)))
        self._last_rotation = rot
        return StepState(
            stamp_ns=self._time_ns, episode_id=self._episode, step=self._step,
            position=position, orientation=np.array(quat), linear_velocity=lin_b,
            angular_velocity=ang_imu, linear_acceleration=specific, ranges=ranges,
            target=self._target.copy(), collision=bool(self._collision),
            collision_with=self._collision, inside_arena=self.arena.contains(position),
            distance_to_target=distance, scenario=self.scenario,
            clipped_commands=self.clipped_commands, last_command=self._last_cmd,
            image_front=self._image_front, image_floor=self._image_floor)

    def close(self):
        """Disconnect the PyBullet client (idempotent)."""
        if self._cid is not None and self._cid >= 0:
            try:
                pb.disconnect(physicsClientId=self._cid)
            except pb.error:
                pass
            self._cid = -1

    def __enter__(self):
        """Use as a context manager; closes on exit."""
        return self

    def __exit__(self, *exc):
        """Close the client."""
        self.close()

    def __del__(self):
        """Best-effort close."""
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
