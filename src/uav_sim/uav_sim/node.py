"""``sim_node``: the PyBullet world behind the topic contract (thin rclpy wrapper).

Publishes under its namespace (default ``uav``): ``odom``, ``pose``, ``imu``, ``range``,
``status``, ``target`` (+ ``camera/{front,floor}/image_raw`` and ``camera_info`` when
``cameras``), and the global ``/clock``; subscribes ``motors/command``; serves ``sim/reset``.

Modes (parameter ``mode``):

- ``lockstep``: after a ``sim/reset`` call and after each step it publishes ``/clock`` and then
  every step topic with the same stamp t, and waits for a ``motors/command`` stamped t; only then
  it advances one control period. Commands with another stamp are ignored and counted (warned,
  throttled). While waiting longer than ``lockstep_warn_after`` [s, wall] it warns (throttled):
  a stall is reported, never silent. Nothing is published before the first ``sim/reset``.
- ``realtime``: a steady-clock timer steps the world every ``1 / (control_hz *
  real_time_factor)`` s with the latest command; a command older than ``command_timeout``
  [s, sim time] is cut to zero PWM (warned). The world is reset at start-up.

Clock: this node is the clock source. It publishes ``/clock`` from the world's sim time and
stamps every message with the world's time, not with its node clock, so it works with
``use_sim_time`` false (the default here) or true; its own timers use the steady (wall) clock
because in lock-step sim time only advances when a command arrives.

Hot path (see README "Lock-step throughput"): step messages are published as CDR bytes packed
into preallocated templates (:class:`uav_common.cdr.WireStepMessages`; the same messages on the
wire, without rclpy's Python -> C conversion), ``motors/command`` is taken raw, and in lock-step
mode :meth:`SimNode.spin_lockstep` waits on a wait set holding only the command subscription and
the ``sim/reset`` service; the other entities (parameter services, watchdog timer) are served by
an executor every ``HOUSEKEEPING_PERIOD`` s (:mod:`uav_common.hot_loop`, which says why not
rclpy's EventsExecutor).
"""
import sys
import time

import numpy as np

from uav_common import qos, topics
from uav_common.cdr import clock_bytes, command_from_wire, TfWire, WireStepMessages
from uav_common.convert import set_stamp, start_from_request
from uav_common.hot_loop import HOUSEKEEPING_PERIOD, spin_hot
from uav_common.node_main import described, reject_unknown_parameters, run_node

#: ``scene/people`` is published this often while people walk [s of sim time] (5 Hz: a viewer
#: sees them move; the per-step cost stays off the lock-step loop)
PEOPLE_PERIOD_S = 0.2
PEOPLE_PERIOD_NS = int(PEOPLE_PERIOD_S * 1e9)


def _descriptor(description, read_only=True, int_range=None, float_range=None,
                choices=None):
    if int_range is not None:
        desc = described(description, 0, int_range, read_only=read_only)
    else:
        desc = described(description, 0.0, float_range, read_only=read_only)
    if choices:
        desc.additional_constraints = f'one of {list(choices)}'
    return desc


#: name -> (default, description, options for _descriptor)
PARAMETERS = {
    'scenario': ('SC0', 'Scenario at start: SC0, SC1, SC2, SC3 or a scene YAML path '
                        '(sim/reset may switch it)', {}),
    'airframe': ('thesis', 'Airframe: thesis | ardrone2 | path to an airframe YAML', {}),
    'physics_hz': (240, 'Physics rate [Hz], a multiple of control_hz',
                   dict(int_range=(1, 10000))),
    'control_hz': (20, 'Control rate [Hz]: one command per 1/control_hz s of sim time',
                   dict(int_range=(1, 1000))),
    'camera_hz': (20, 'Camera render rate [Hz], divides control_hz', dict(int_range=(1, 1000))),
    'rangers': (True, 'Compute the ten ultrasonic rangers (else they read +inf)', {}),
    'cameras': (False, 'Render and publish the front and floor cameras', {}),
    'ray_count': (16, 'Rays per ranger cone', dict(int_range=(1, 1000))),
    'ranger_fov': (0.5236, 'Full cone angle of each ranger [rad]',
                   dict(float_range=(0.01, 3.0))),
    'image_size': (64, 'Camera image width = height [px]', dict(int_range=(8, 1024))),
    'camera_fov_deg': (60.0, 'Vertical field of view of the cameras [deg]',
                       dict(float_range=(1.0, 179.0))),
    'sampler': ('discretized_uniform', 'Start-state sampler',
                dict(choices=('discretized_uniform', 'uniform', 'fixed'))),
    'imu_noise_std': (0.0, 'IMU white-noise std [rad/s and m/s^2]',
                      dict(float_range=(0.0, 10.0))),
    'motor_lag': (False, 'First-order motor lag (airframe time constant)', {}),
    'command_delay_s': (0.0, 'Actuation delay [s]: the previous command acts this long into '
                             'each step', dict(float_range=(0.0, 1.0))),
    'seed': (-1, 'Seed of the world RNG; -1 = fresh entropy', dict(int_range=(-1, 2**31 - 1))),
    'mode': (qos.LOCKSTEP, 'Stepping mode', dict(choices=qos.MODES)),
    'real_time_factor': (1.0, 'realtime mode: sim seconds per wall second',
                         dict(float_range=(0.01, 1000.0))),
    'command_timeout': (0.5, 'realtime mode: a command older than this [s, sim time] is cut '
                             'to zero PWM', dict(float_range=(0.0, 3600.0), read_only=False)),
    'lockstep_warn_after': (2.0, 'lockstep mode: warn when no matching command arrived for '
                                 'this long [s, wall]',
                            dict(float_range=(0.01, 3600.0), read_only=False)),
}


class _TfPublisher:
    """Publish ``/tf`` (world -> base_link) every step and ``/tf_static`` once.

    ``/tf`` carries the step's stamp and goes out as preserialized CDR like the step topics
    (:class:`uav_common.cdr.TfWire`); ``/tf_static`` (transient local) holds the rangers' and
    cameras' frames of :mod:`uav_sim.frames`.
    """

    def __init__(self, node, hull_half_extents):
        from geometry_msgs.msg import TransformStamped
        from tf2_msgs.msg import TFMessage
        from uav_sim.frames import static_transforms
        self._pub = node.create_publisher(TFMessage, topics.TF, qos.tf_qos())
        self._static_pub = node.create_publisher(TFMessage, topics.TF_STATIC,
                                                 qos.tf_static_qos())
        self._wire = TfWire()
        static = TFMessage()
        for child, xyz, quat in static_transforms(hull_half_extents):
            s = TransformStamped()
            s.header.frame_id, s.child_frame_id = topics.FRAME_BASE, child
            tr, q = s.transform.translation, s.transform.rotation
            tr.x, tr.y, tr.z = (float(v) for v in xyz)
            q.x, q.y, q.z, q.w = (float(v) for v in quat)
            static.transforms.append(s)
        self._static = static

    def publish(self, state):
        """One world -> base_link of ``state``; the static frames with the first state."""
        if self._static is not None:
            for s in self._static.transforms:
                set_stamp(s.header.stamp, state.stamp_ns)
            self._static_pub.publish(self._static)
            self._static = None
        self._pub.publish(self._wire.fill(state.stamp_ns, state.position, state.orientation))


def _marker(spec, stamp_ns):
    """visualization_msgs/Marker of a :class:`uav_sim.markers.MarkerSpec`."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker
    m = Marker()
    m.header.frame_id = topics.FRAME_WORLD
    set_stamp(m.header.stamp, stamp_ns)
    m.ns, m.id, m.type, m.action, m.text = spec.ns, spec.id, spec.type, Marker.ADD, spec.text
    _set_pose(m, spec)
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in spec.scale)
    m.color.r, m.color.g, m.color.b, m.color.a = (float(v) for v in spec.color)
    m.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in spec.points]
    return m


def _set_pose(m, spec):
    p, q = m.pose.position, m.pose.orientation
    p.x, p.y, p.z = (float(v) for v in spec.position)
    q.x, q.y, q.z, q.w = (float(v) for v in spec.orientation)


class _MarkerPublisher:
    """Publish the scene for viewers (:mod:`uav_sim.markers`).

    ``scene/markers`` (transient local, so a viewer that joins late sees it): bodies, flight
    limit and target, at every episode start. ``scene/people``: the walking people, at every
    episode start and then every :data:`PEOPLE_PERIOD_S` of sim time while they walk; their
    messages are built once per scene and only moved (serializing markers costs ~20 us each).
    """

    def __init__(self, node, world):
        from visualization_msgs.msg import MarkerArray
        self._world = world
        self._scene_pub = node.create_publisher(MarkerArray, topics.SCENE_MARKERS,
                                                qos.markers_qos())
        self._people_pub = node.create_publisher(MarkerArray, topics.SCENE_PEOPLE,
                                                 qos.markers_qos())
        self._scene_msg = MarkerArray()
        self._people_msg = MarkerArray()
        self._scene = None
        self._static = []
        self._people_at_ns = 0

    def publish(self, state):
        """Publish when ``state`` starts an episode, or when the people are due."""
        from uav_sim.markers import people_markers, static_markers, target_marker
        world = self._world
        if world.scene is not self._scene:          # a reset may load another scenario
            self._scene = world.scene
            self._static = [_marker(m, 0) for m in static_markers(world.scene)]
            self._people_msg.markers = [_marker(m, 0)
                                        for m in people_markers(world.people_poses())]
        start = state.step == 0
        if start:
            for m in self._static:
                set_stamp(m.header.stamp, state.stamp_ns)
            self._scene_msg.markers = self._static + [_marker(target_marker(state.target),
                                                              state.stamp_ns)]
            self._scene_pub.publish(self._scene_msg)
        people = self._people_msg.markers
        if people and (start or state.stamp_ns - self._people_at_ns >= PEOPLE_PERIOD_NS):
            for m, spec in zip(people, people_markers(world.people_poses())):
                set_stamp(m.header.stamp, state.stamp_ns)
                _set_pose(m, spec)
            self._people_pub.publish(self._people_msg)
            self._people_at_ns = state.stamp_ns


def _make_node():
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock as ClockMsg
    from uav_msgs.msg import MotorCommand
    from uav_msgs.srv import ResetEpisode

    from uav_sim.scene import SceneError
    from uav_sim.world import InvalidCommand, StartState, World, WorldConfig

    class SimNode(Node):
        """The simulator node (see the module docstring)."""

        def __init__(self):
            super().__init__('sim')
            p = {}
            for name, (default, text, opts) in PARAMETERS.items():
                opts = dict(opts)
                read_only = opts.pop('read_only', True)
                p[name] = self.declare_parameter(
                    name, default, _descriptor(text, read_only=read_only, **opts)).value
            # rclpy silently ignores overrides of undeclared parameters: make a typo fail
            reject_unknown_parameters(self)
            if p['mode'] not in qos.MODES:
                raise ValueError(f'parameter mode={p["mode"]!r} not one of {qos.MODES}')
            self._mode = p['mode']
            self.lockstep = self._mode == qos.LOCKSTEP
            """True in lock-step mode (``main`` then spins :meth:`spin_lockstep`)."""
            config = WorldConfig(
                scenario=p['scenario'], airframe=p['airframe'], physics_hz=p['physics_hz'],
                control_hz=p['control_hz'], camera_hz=p['camera_hz'], rangers=p['rangers'],
                cameras=p['cameras'], ray_count=p['ray_count'], ranger_fov=p['ranger_fov'],
                image_size=p['image_size'], camera_fov_deg=p['camera_fov_deg'],
                sampler=p['sampler'], imu_noise_std=p['imu_noise_std'],
                motor_lag=p['motor_lag'], command_delay_s=p['command_delay_s'])
            self._world = World(config, seed=p['seed'] if p['seed'] >= 0 else None)
            self._command_timeout_ns = int(p['command_timeout'] * 1e9)
            self._warn_after = float(p['lockstep_warn_after'])
            self.add_on_set_parameters_callback(self._on_set_parameters)
            front = self._world.cameras[0]
            self._wire = WireStepMessages(config.ranger_fov, config.ranger_max_range,
                                          images=config.cameras, image_size=config.image_size,
                                          focal_px=front.focal_px if front else None)
            sensor_qos = qos.sensor_qos(self._mode)
            self._pubs = [self.create_publisher(msg_type, name, sensor_qos)
                          for name, msg_type in self._wire.topics()]
            self._clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, qos.clock_qos())
            self._tf = _TfPublisher(self, self._world.airframe.hull_half_extents)
            self._markers = _MarkerPublisher(self, self._world)
            # raw: the callback gets the CDR bytes (parsed by uav_common.cdr.command_from_wire)
            self._command_sub = self.create_subscription(
                MotorCommand, topics.MOTOR_COMMAND, self._on_command, qos.command_qos(),
                raw=True)
            self._reset_srv = self.create_service(ResetEpisode, topics.SRV_RESET,
                                                  self._on_reset)
            self._SceneError, self._InvalidCommand = SceneError, InvalidCommand
            self._StartState = StartState
            self._steady = Clock(clock_type=ClockType.STEADY_TIME)
            self._state = None
            self._ignored = 0
            self._rejected = 0
            self._clipped_logged = 0
            self._published_at = time.monotonic()
            self._pwm = np.zeros(4, dtype=np.float64)
            self._pwm_at_ns = 0
            self._pwm_stamp = 0           # the sender's stamp of the command held
            self._cut = False
            self.steps = 0
            self._publish_clock(self._world.time_ns)
            if self._mode == qos.LOCKSTEP:
                self.create_timer(0.5, self._watchdog, clock=self._steady)
            else:
                period = 1.0 / (config.control_hz * p['real_time_factor'])
                self._publish(self._world.reset())
                self.create_timer(period, self._tick, clock=self._steady)
            self.get_logger().info(
                f'sim ready: mode={self._mode} scenario={self._world.scenario} '
                f'airframe={config.airframe} (hover PWM {self._world.airframe.hover_pwm():.2f}) '
                f'physics={config.physics_hz} Hz control={config.control_hz} Hz '
                f'rangers={config.rangers} cameras={config.cameras}')

        # -------------------------------------------------------------- helpers
        def _on_set_parameters(self, params):
            for param in params:
                if param.name == 'command_timeout':
                    self._command_timeout_ns = int(param.value * 1e9)
                elif param.name == 'lockstep_warn_after':
                    self._warn_after = float(param.value)
            return SetParametersResult(successful=True)

        def _publish_clock(self, stamp_ns):
            self._clock_pub.publish(clock_bytes(stamp_ns))

        def _publish(self, state):
            self._state = state
            payloads = self._wire.fill(state)
            self._publish_clock(state.stamp_ns)
            for pub, data in zip(self._pubs, payloads):
                pub.publish(data)
            self._tf.publish(state)
            self._markers.publish(state)
            self._published_at = time.monotonic()

        # -------------------------------------------------------------- callbacks
        def _on_command(self, data):
            try:
                stamp, pwm = command_from_wire(data)
            except ValueError as exc:
                self._rejected += 1
                self.get_logger().error(f'rejected malformed motors/command: {exc} '
                                        f'({self._rejected} so far)', throttle_duration_sec=2.0)
                return
            if self._mode == qos.REALTIME:
                if not np.all(np.isfinite(pwm)):
                    self._rejected += 1
                    self.get_logger().error(
                        f'rejected non-finite motors/command stamped {stamp} ns: pwm '
                        f'{pwm.tolist()} ({self._rejected} so far)', throttle_duration_sec=2.0)
                    return
                self._pwm = pwm
                self._pwm_at_ns = self._world.time_ns
                self._pwm_stamp = stamp
                self._cut = False
                return
            if self._state is None or stamp != self._state.stamp_ns:
                self._ignored += 1
                expected = 'none (call sim/reset first)' if self._state is None else \
                    str(self._state.stamp_ns)
                self.get_logger().warn(
                    f'ignored motors/command stamped {stamp} ns, waiting for {expected} '
                    f'({self._ignored} ignored so far)', throttle_duration_sec=2.0)
                return
            try:
                state = self._world.step(pwm)
            except self._InvalidCommand as exc:
                self._rejected += 1
                self.get_logger().error(f'rejected command stamped {stamp}: {exc} '
                                        f'({self._rejected} so far)', throttle_duration_sec=2.0)
                return
            self.steps += 1
            self._log_clipping(stamp)
            self._publish(state)

        def _log_clipping(self, stamp):
            clipped = self._world.clipped_commands
            if clipped > self._clipped_logged:
                self.get_logger().warn(
                    f'clipped {clipped - self._clipped_logged} PWM value(s) outside [0, 100] '
                    f'(motors/command stamped {stamp} ns; {clipped} so far)',
                    throttle_duration_sec=2.0)
                self._clipped_logged = clipped

        def _tick(self):
            if self._world.time_ns - self._pwm_at_ns > self._command_timeout_ns:
                if not self._cut and self._pwm.any():
                    self.get_logger().warn(
                        f'no motors/command for {self._command_timeout_ns / 1e9:.2f} s sim '
                        f'time: PWM cut to 0', throttle_duration_sec=2.0)
                self._cut = True
                self._pwm[:] = 0.0
            self.steps += 1
            self._publish(self._world.step(self._pwm))
            self._log_clipping(self._pwm_stamp)

        def _watchdog(self):
            if self._state is None:
                return
            waited = time.monotonic() - self._published_at
            if waited > self._warn_after:
                self.get_logger().warn(
                    f'lock-step: no motors/command stamped {self._state.stamp_ns} ns for '
                    f'{waited:.1f} s ({self._ignored} commands with other stamps ignored, '
                    f'{self._rejected} rejected)', throttle_duration_sec=5.0)

        def _on_reset(self, request, response):
            try:
                start = start_from_request(request)
                if start is not None:
                    start = self._StartState(**start)
                target = None
                if request.use_target:
                    t = request.target
                    target = np.array([t.x, t.y, t.z])
                state = self._world.reset(
                    seed=request.seed if request.use_seed else None,
                    scenario=request.scenario or None, start=start, target=target)
            except (ValueError, RuntimeError, self._SceneError) as exc:
                response.success = False
                response.message = str(exc)
                self.get_logger().error(f'sim/reset refused: {exc}')
                return response
            self._pwm[:] = 0.0
            self._pwm_at_ns = state.stamp_ns
            self._publish(state)
            response.success = True
            response.message = ''
            set_stamp(response.stamp, state.stamp_ns)
            response.episode_id = state.episode_id
            pose = response.start_pose
            pose.position.x, pose.position.y, pose.position.z = state.position.tolist()
            q = pose.orientation
            q.x, q.y, q.z, q.w = state.orientation.tolist()
            response.target.x, response.target.y, response.target.z = state.target.tolist()
            return response

        def spin_lockstep(self):
            """Serve the lock-step hot path until shutdown (``run_node``'s ``spin``).

            The command subscription and the reset service in one reused wait set
            (:func:`uav_common.hot_loop.spin_hot`); the node's other entities (parameter
            services, watchdog timer) are served every ``HOUSEKEEPING_PERIOD`` s.
            """
            spin_hot(self, [(self._command_sub, self._on_command)],
                     [(self._reset_srv, self._on_reset)], HOUSEKEEPING_PERIOD)

        def destroy_node(self):
            """Close the world, then destroy the node."""
            self._world.close()
            super().destroy_node()

    return SimNode()


def main(args=None):
    """Entry point of ``sim_node``."""
    sys.exit(run_node(_make_node, args, spin=_spin))


def _spin(node):
    """Lock-step: the hot loop; real-time: the plain executor."""
    import rclpy
    if node.lockstep:
        node.spin_lockstep()
    else:
        rclpy.spin(node)
