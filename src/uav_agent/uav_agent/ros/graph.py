"""The agent's side of the lock-step contract over ROS (imports rclpy; not part of the core).

:class:`GraphStepper` has the stepper interface of :mod:`uav_agent.loop`: ``reset`` calls
``sim/reset`` and waits for the first observation; ``send`` publishes ``motors/command`` stamped
with the observation's stamp and returns at once (the caller learns while the sim steps);
``receive`` spins until every required topic of the next stamp arrived and returns the
:class:`uav_common.state.StepState`, or raises :class:`ObservationTimeout` naming the missing
topics. Also: :func:`launch_graph`, which brings up the nodes the trainer needs.
"""
import collections
import copy
import os
from pathlib import Path
import signal
import subprocess
import threading
import time

import numpy as np
import yaml

from uav_agent.errors import ObservationTimeout
from uav_common import qos, topics
from uav_common.process import die_with_parent


def _stamp_ns(stamp):
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _is_recorder(node_name, recorder_name):
    """Tell whether a subscription's node is the recorder ``recorder_name``.

    Its own node, or its helper ``<name>_subscriptions`` (which takes the messages when
    ``take_period_s`` > 0).
    """
    return node_name in (recorder_name, f'{recorder_name}_subscriptions')


class GraphStepper:
    """Lock-step client of the sim node (see module doc)."""

    def __init__(self, node, executor, required_topics, timeout_s=5.0, reset_timeout_s=None,
                 background=False, namespace=None):
        """Subscribe to ``required_topics`` (names of :mod:`uav_common.topics`).

        ``namespace``: the vehicle whose sim this stepper drives, e.g. ``uav1`` of a fleet
        (its topics, service and clock are taken under ``/<namespace>``,
        :func:`uav_common.topics.fleet_name`); None = the node's own namespace.

        ``background``: spin ``executor`` in a thread of its own, so messages are taken and
        deserialised while the caller runs its gradient update (torch releases the GIL in its
        kernels); the caller then only waits on a condition variable. Call :meth:`close`.
        """
        from uav_common.lockstep import RawStepCollector
        from uav_msgs.msg import MotorCommand
        from uav_msgs.srv import ResetEpisode
        from uav_agent.ros.contract import message_types
        self.node = node
        self.namespace = namespace
        self.executor = executor
        self.timeout_s = float(timeout_s)
        self.reset_timeout_s = float(reset_timeout_s or max(10.0, timeout_s))
        # raw subscriptions: the step's CDR bytes go straight into a StepState (uav_common.cdr),
        # no Python message objects on the hot path (about half the client's CPU per step)
        self.collector = RawStepCollector(required_topics)
        self._complete = collections.deque(maxlen=8)
        self._last_cmd = np.zeros(4, dtype=np.float32)
        self._cv = threading.Condition()
        sensor_qos = qos.sensor_qos(qos.LOCKSTEP)
        self._subs = [node.create_subscription(message_types()[name], self.topic(name),
                                               self._callback(name), sensor_qos, raw=True)
                      for name in required_topics]
        self._pub = node.create_publisher(MotorCommand, self.topic(topics.MOTOR_COMMAND),
                                          qos.command_qos())
        self._client = node.create_client(ResetEpisode, self.topic(topics.SRV_RESET))
        self._srv_type = ResetEpisode
        self._cmd = MotorCommand()
        self._cmd.header.frame_id = topics.FRAME_BASE
        self._stamp_ns = None
        self.resets = 0
        self.give_up = lambda: False
        """Callable: True ends any wait at once (e.g. the graph's launcher exited), so a dead
        sim is reported when it dies, not after ``timeout_s``."""
        self._closed = False
        self._thread = None
        if background:
            self._thread = threading.Thread(target=self._spin_forever, daemon=True,
                                            name='graph_stepper_spin')
            self._thread.start()

    def topic(self, name):
        """Name of contract topic ``name`` for this stepper's vehicle (as given without one)."""
        return name if self.namespace is None else topics.fleet_name(self.namespace, name)

    def _of(self):
        return '' if self.namespace is None else f' of {self.namespace}'

    def _spin_forever(self):
        while not self._closed and self.node.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutdown races end the thread
                if self._closed or not self.node.context.ok():
                    break
                raise
            with self._cv:
                self._cv.notify_all()

    def close(self):
        """Stop the background spin thread (if any)."""
        self._closed = True
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _callback(self, name):
        add = self.collector.add
        complete = self._complete
        last = self._last_cmd
        cv = self._cv

        def on_message(msg):
            state = add(name, msg, time.monotonic(), last)
            if state is not None:
                with cv:
                    complete.append(state)
                    cv.notify_all()
        return on_message

    def _spin_until(self, predicate, timeout_s):
        deadline = time.monotonic() + timeout_s
        if self._thread is not None:
            with self._cv:
                while not predicate():
                    left = deadline - time.monotonic()
                    if left <= 0 or not self.node.context.ok() or self.give_up():
                        return predicate()
                    self._cv.wait(min(left, 0.05))
            return True
        from rclpy.executors import ExternalShutdownException
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0 or not self.node.context.ok() or self.give_up():
                return predicate()
            try:
                self.executor.spin_once(timeout_sec=min(left, 0.1))
            except ExternalShutdownException:
                return predicate()   # the context went down: the caller stops and saves
        return True

    def wait_for_sim(self, timeout_s):
        """Wait until ``sim/reset`` is served; False on timeout or when :attr:`give_up`."""
        self._spin_until(self._client.service_is_ready, timeout_s)
        return self._client.service_is_ready()

    def wait_for_inputs(self, timeout_s, settle_s=0.5):
        """Wait until every step topic is published and the encoder reads both images.

        The encoder's images matter when the codes are among the step topics. False on
        timeout or :attr:`give_up`.

        A volatile reliable writer drops what it publishes before a reader matched it: a first
        reset before the encoder's image readers matched the sim's writers loses the first
        step's images, so its codes never come (the graph would wait for each other).
        """
        if not self._spin_until(lambda: not self.inputs_missing(), timeout_s):
            return False
        self._spin_until(lambda: False, settle_s)   # the readers seen before every match
        return True

    def inputs_missing(self):
        """Return the step topics without a publisher, and the images the encoder misses.

        The encoder is the node that publishes the codes; a camera image it does not subscribe
        to yet is missing too (another reader, e.g. the recorder, does not count).
        """
        missing = [name for name, sub in zip(self.collector.required, self._subs)
                   if sub.get_publisher_count() < 1]
        if topics.ENCODER_CODES in self.collector.required:
            codes = self.node.resolve_topic_name(self.topic(topics.ENCODER_CODES))
            encoders = {(i.node_name, i.node_namespace)
                        for i in self.node.get_publishers_info_by_topic(codes)}
            for name in (topics.CAMERA_FRONT_IMAGE, topics.CAMERA_FLOOR_IMAGE):
                image = self.node.resolve_topic_name(self.topic(name))
                readers = {(i.node_name, i.node_namespace)
                           for i in self.node.get_subscriptions_info_by_topic(image)}
                if not encoders & readers:
                    missing.append(f'{name} (not read by the encoder)')
        return missing

    def wait_for_recorder(self, timeout_s, report_topic=None, recorder_name='recorder',
                          settle_s=0.5):
        """Wait until a recorder subscribes to every topic of a step (nothing lost at start).

        The recorder discovers topics by polling, so the first messages of a run could be
        published before it subscribed. True once the node ``recorder_name`` subscribes to every
        step topic, ``pose``, ``/clock``, ``motors/command`` and ``report_topic`` (the
        ``agent/episode`` publisher, optional), and this node's own writers (the commands, the
        reports) have matched every reader the graph shows; False on timeout.
        """
        from uav_common.topics import CLOCK, MOTOR_COMMAND, POSE
        names = [self.node.resolve_topic_name(self.topic(n)) for n in
                 (*self.collector.required, POSE, CLOCK, MOTOR_COMMAND)]
        own = [self._pub]
        if report_topic is not None:
            names.append(report_topic.topic_name)
            own.append(report_topic)

        def recorded(name):
            return any(_is_recorder(info.node_name, recorder_name)
                       for info in self.node.get_subscriptions_info_by_topic(name))

        def matched(pub):
            # the graph lists a reader once its node announced it, which can be a while
            # (seconds on a loaded machine) before this writer matched it in DDS; what the
            # writer publishes before the match is lost to that reader
            return pub.get_subscription_count() >= self.node.count_subscribers(pub.topic_name)
        if not self._spin_until(lambda: (all(recorded(n) for n in names)
                                         and all(matched(p) for p in own)), timeout_s):
            return False
        # the graph shows the recorder's readers before every writer (the sim's among them) has
        # matched them; a volatile reliable writer drops what it publishes before the match
        self._spin_until(lambda: False, settle_s)
        return True

    def wait_for_recorder_if_present(self, timeout_s=30.0, recorder_name='recorder',
                                     discovery_s=2.0):
        """When a node ``recorder_name`` runs in this namespace, wait until it records.

        For nodes that start a recorded run (pid, policy): their first commands then land in
        the bag. A recorder launched beside them may take a moment to show in the graph: it is
        looked for during ``discovery_s``. Returns None when no recorder runs, else
        :meth:`wait_for_recorder`'s result.
        """
        ns = self.node.get_namespace()

        def present():
            return any(name == recorder_name and space == ns
                       for name, space in self.node.get_node_names_and_namespaces())
        if not self._spin_until(present, discovery_s):
            return None
        return self.wait_for_recorder(timeout_s, recorder_name=recorder_name)

    def recorder_alive(self, recorder_name='recorder'):
        """Tell whether the node ``recorder_name`` still subscribes to ``motors/command``."""
        from uav_common.topics import MOTOR_COMMAND
        name = self.node.resolve_topic_name(self.topic(MOTOR_COMMAND))
        return any(_is_recorder(info.node_name, recorder_name)
                   for info in self.node.get_subscriptions_info_by_topic(name))

    def drain(self, publishers, timeout_s=5.0):
        """Wait until every reliable subscriber acknowledged ``publishers``; then a moment more.

        Called before the graph stops, so the recorder holds (and takes) the last messages.
        """
        from rclpy.duration import Duration
        for pub in publishers:
            pub.wait_for_all_acked(Duration(seconds=timeout_s))
        time.sleep(0.3)  # > the recorder's take period and the sim's last publish

    def reset(self, seed=None, start=None, target=None):
        """Call ``sim/reset`` (seed, optional start, target); returns the first StepState.

        ``start``: (position (3,) [m, world], rpy (3,) [rad]) or an object with ``position``,
        ``rpy``, ``linear_velocity`` [world] and ``angular_velocity`` [body].
        """
        from uav_common.convert import fill_reset_request, stamp_to_ns
        if start is not None and not hasattr(start, 'position'):
            start = _Start(np.asarray(start[0], float), np.asarray(start[1], float))
        req = fill_reset_request(self._srv_type.Request(), seed=seed, start=start,
                                 target=target)
        if not self._client.service_is_ready() and not self.wait_for_sim(self.reset_timeout_s):
            raise ObservationTimeout(f'service {self.topic(topics.SRV_RESET)} not available '
                                     f'within {self.reset_timeout_s:g} s', (topics.SRV_RESET,))
        self._last_cmd[:] = 0.0
        prev = self._stamp_ns
        # The sim publishes the episode's first observation (step 0) before it answers. That
        # observation alone completes the reset: a first service response can be lost while
        # DDS is still matching the client's response reader (rmw_fastrtps), and waiting for it
        # would stall the run.
        first = []

        def started():
            if not first:
                q = self._complete
                while q:
                    s = q.popleft()
                    if s.step == 0 and (prev is None or s.stamp_ns > prev):
                        first.append(s)
                        break
            return bool(first) or future.done()
        future = self._client.call_async(req)
        if not self._spin_until(started, self.reset_timeout_s):
            self._client.remove_pending_request(future)
            raise ObservationTimeout(f'no answer from {self.topic(topics.SRV_RESET)} and no first '
                                     f'observation within {self.reset_timeout_s:g} s; missing '
                                     f'topic(s): {", ".join(self.collector.missing())}',
                                     self.collector.missing())
        self.resets += 1
        if first:
            if not future.done():
                self._client.remove_pending_request(future)
            self._stamp_ns = first[0].stamp_ns
            return first[0]
        resp = future.result()
        if not resp.success:
            raise RuntimeError(f'{self.topic(topics.SRV_RESET)} refused the reset: {resp.message}')
        stamp = stamp_to_ns(resp.stamp)
        return self._wait(lambda s: s == stamp, f'stamp {stamp} ns (first of the episode)')

    def send(self, pwm):
        """Publish ``pwm`` (4,) [%] stamped with the current observation's stamp."""
        s = self._stamp_ns
        self._cmd.header.stamp.sec = s // 1_000_000_000
        self._cmd.header.stamp.nanosec = s % 1_000_000_000
        self._cmd.pwm[:] = pwm
        np.clip(pwm, 0.0, 100.0, out=self._last_cmd)
        self._pub.publish(self._cmd)

    def receive(self):
        """Return the StepState of the next stamp (after the command just sent)."""
        cur = self._stamp_ns
        return self._wait(lambda s: s > cur, f'the stamp after {cur} ns')

    def _pop(self, accept):
        q = self._complete
        while q:
            state = q.popleft()
            if accept(state.stamp_ns):
                return state
        return None

    def _wait(self, accept, what):
        found = []

        def ready():
            if not found:
                state = self._pop(accept)
                if state is not None:
                    found.append(state)
            return bool(found)
        if not self._spin_until(ready, self.timeout_s):
            missing = self.collector.missing()
            raise ObservationTimeout(
                f'observation for {what}{self._of()} incomplete after {self.timeout_s:g} s; '
                f'missing topic(s): {", ".join(missing) or "none"}', missing)
        self._stamp_ns = found[0].stamp_ns
        return found[0]


class _Start:
    def __init__(self, position, rpy):
        self.position, self.rpy = position, rpy
        self.linear_velocity = self.angular_velocity = np.zeros(3)


def launch_graph(graph_file, run_dir, run_name, record, seed, scenario, airframe,
                 bag_dir, extra_sim_params=None, append_bag=False, vehicles=None):
    """Write the run's launch YAML (from ``graph_file``) and start the launcher process.

    Drops the recorder when ``record`` is false; sets the recorder's output to
    ``bag_dir/run_name`` (``append_bag``: continue the bag there, a resumed run) and the sim's
    seed, scenario and airframe. ``vehicles``: namespaces of a fleet (``uav0``, ``uav1``, ...;
    :func:`uav_common.topics.fleet_namespaces`): every node of the file runs once per vehicle in
    its namespace with the global topics remapped under it, vehicle k's sim seeded
    :func:`uav_agent.loop.vehicle_seed`, and each vehicle's recorder writing its own topics to
    ``bag_dir/run_name/<namespace>``. Returns (Popen, bag path, path of the written YAML).
    """
    from uav_agent.loop import vehicle_seed
    from uav_common.launch_config import node_entries, read_launch_yaml
    from uav_common.launcher import find_executable
    source = Path(graph_file).resolve()
    # the copy lives in the run folder: $(dirname) keeps meaning the original file's folder
    data = yaml.safe_load(yaml.safe_dump(read_launch_yaml(source)).replace(
        '$(dirname)', str(source.parent)))
    if not record:
        data['launch'] = [a for a in data['launch']
                          if not (isinstance(a, dict) and a.get('node', {}).get('exec')
                                  == 'recorder')]
    fleet = list(vehicles or [])
    if len(fleet) > 1:
        actions = []
        for action in data['launch']:
            if not (isinstance(action, dict) and 'node' in action):
                actions.append(action)
                continue
            for ns in fleet:
                node = copy.deepcopy(action['node'])
                node['namespace'] = ns
                node['remap'] = list(node.get('remap', [])) + [
                    {'from': a, 'to': b} for a, b in topics.fleet_remaps(ns)]
                actions.append({'node': node})
        data['launch'] = actions
    bag = None
    for node in node_entries(data):
        params = node.setdefault('param', [])
        k = fleet.index(node['namespace']) if len(fleet) > 1 else 0
        if node.get('exec') == 'recorder':
            bag = str(Path(bag_dir) / run_name)
            out_dir, name = (bag_dir, run_name) if len(fleet) < 2 else (bag, node['namespace'])
            params.extend({'name': key, 'value': v} for key, v in (
                ('output_dir', str(out_dir)), ('run_name', name), ('append', bool(append_bag))))
            if len(fleet) > 1:     # its vehicle's topics only
                params.append({'name': 'include', 'value': [f'/{node["namespace"]}/.*']})
        if node.get('pkg') == 'uav_sim':
            params.extend({'name': key, 'value': v} for key, v in dict(
                {'seed': vehicle_seed(seed, k), 'scenario': scenario, 'airframe': airframe},
                **(extra_sim_params or {})).items())
    out = Path(run_dir) / 'graph.yaml'
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    exe = find_executable('uav_common', 'launch')
    proc = subprocess.Popen([exe, str(out)], start_new_session=True,
                            preexec_fn=die_with_parent)
    return proc, bag, str(out)


def stop_graph(proc, timeout_s=15.0):
    """SIGINT the launcher (it stops its nodes), SIGKILL after ``timeout_s``; returns its code."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            return proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            return proc.wait()
    return proc.returncode
