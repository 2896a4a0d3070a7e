"""Recorder node: every topic of the graph, serialized as received, into a rosbag2 MCAP bag.

Polls the graph (``get_topic_names_and_types``) every ``discovery_period_s`` and subscribes
to each new topic that passes the include/exclude filter and has a publisher, with a raw
subscription (no deserialization) whose QoS is adapted to the publishers' offers as rosbag2's
``adapt_request_to_offers`` does: reliable if all publishers are reliable, transient local if
all are. log_time = the rmw receive time, publish_time = the DDS source time [ns, system
clock], as ``ros2 bag record`` without ``--use-sim-time``. SIGINT / SIGTERM finalize the bag.
Departure from rosbag2 (why): with ``take_period_s`` > 0 (default 10 ms) the subscriptions
live on a second node that is never spun, and a timer takes everything queued on every topic
(``Subscription.handle.take_message``, the call rclpy's executor makes) in one go. An rclpy
executor cycle per message costs far more than the take itself, and the recorder must keep up
with the whole graph without slowing the lock-step loop; the DDS receive time is kept as
log_time, so batching changes no timestamp. (rclpy's EventsExecutor would be the cleaner fix;
in this Jazzy build its timers do not fire and it ignores shutdown.)
"""
import datetime
import os
import socket
import subprocess
import sys

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
import rclpy.logging
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from uav_bag.config import (default_output_dir, default_run_name, RecorderConfig,
                            TopicFilter)
from uav_bag.errors import BagError
from uav_bag.qos_yaml import dump_qos, QosSpec
from uav_bag.reader import message_class
from uav_bag.writer import BagWriter, WriterConfig
from uav_common.node_main import described, reject_unknown_parameters, run_node

_POLICY_ENUMS = (('history', HistoryPolicy), ('reliability', ReliabilityPolicy),
                 ('durability', DurabilityPolicy), ('liveliness', LivelinessPolicy))


def _ns(duration) -> int:
    return int(getattr(duration, 'nanoseconds', 0))


def qos_spec(profile: QoSProfile) -> QosSpec:
    """Convert an rclpy QoSProfile (as reported for an endpoint) to rosbag2's vocabulary."""
    names = {}
    for key, enum in _POLICY_ENUMS:
        value = getattr(profile, key)
        try:
            name = enum(int(value)).name.lower()
        except ValueError:
            name = 'unknown'
        names[key] = name
    liveliness = names['liveliness']
    if liveliness not in ('system_default', 'automatic', 'manual_by_topic', 'best_available'):
        liveliness = 'unknown'
    return QosSpec(history=names['history'], depth=int(profile.depth),
                   reliability=names['reliability'], durability=names['durability'],
                   deadline_ns=_ns(profile.deadline), lifespan_ns=_ns(profile.lifespan),
                   liveliness=liveliness,
                   liveliness_lease_duration_ns=_ns(profile.liveliness_lease_duration),
                   avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def _git_revision() -> str:
    ws = os.environ.get('UAV_WS') or os.getcwd()
    try:
        out = subprocess.run(['git', '-C', ws, 'describe', '--always', '--dirty', '--abbrev=40'],
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else 'unknown'
    except (OSError, subprocess.SubprocessError):
        return 'unknown'


class RecorderNode(Node):
    """Records every (filtered) topic into ``<output_dir>/<run>/<run>.mcap``."""

    def __init__(self):
        super().__init__('recorder')
        self.config = self._read_config()
        reject_unknown_parameters(self)
        cfg = self.config
        self._filter = TopicFilter(cfg.include, cfg.exclude)
        self.run_name = cfg.run_name or default_run_name()
        out_dir = cfg.output_dir or default_output_dir()
        self.bag_dir = os.path.join(out_dir, self.run_name)
        self._writer = BagWriter(self.bag_dir, self.run_name, cfg.writer,
                                 run_metadata=self._run_metadata(), append=cfg.append)
        if self._writer.appended_files:
            self.get_logger().info(f'appending to {self.bag_dir}: {self._writer.appended_files} '
                                   f'earlier file(s), {self._writer.message_count} messages')
        self._subs = {}
        self._takes = []        # (subscription, writer handle) for _take_all
        self._sub_node = None
        # Wall-clock timers: with use_sim_time (the whole graph runs with it) a ROS-time timer
        # would not fire while sim time stands still, e.g. before the first lock-step step, and
        # topics would be discovered only once the run had started (their first messages lost).
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if cfg.take_period_s > 0:
            # without the command line's arguments: a launcher's `-r __node:=recorder` would
            # rename this helper too ("Publisher already registered for node name")
            self._sub_node = Node(f'{self.get_name()}_subscriptions',
                                  namespace=self.get_namespace(), context=self.context,
                                  use_global_arguments=False, enable_rosout=False)
            self.create_timer(cfg.take_period_s, self._take_all, clock=steady)
        self._skipped = set()
        self.create_timer(cfg.discovery_period_s, self._discover, clock=steady)
        self.create_timer(min(0.25, cfg.writer.chunk_max_age_s / 2), self._writer.tick,
                          clock=steady)
        self.get_logger().info(f'recording to {self._writer.files[-1]}')
        self._discover()

    # -- parameters --------------------------------------------------------------------------
    def _declare(self, name, default, description, between=None):
        desc = described(description, default, between)
        return self.declare_parameter(name, default, desc).value

    def _read_config(self) -> RecorderConfig:
        d = RecorderConfig()
        w = WriterConfig()
        sa = ParameterType.PARAMETER_STRING_ARRAY
        values = dict(
            output_dir=self._declare('output_dir', d.output_dir,
                                     'bag root directory; empty = $UAV_WS/bags or ./bags'),
            run_name=self._declare('run_name', d.run_name,
                                   'bag name (directory and file stem); empty = timestamped'),
            append=self._declare('append', d.append, 'continue a bag already in the run '
                                 'directory with a new file (resume); else refuse it'),
            include=tuple(self.declare_parameter(
                'include', [''], ParameterDescriptor(
                    type=sa, read_only=True,
                    description='regexes (full match) of topics to record; empty = all')).value),
            exclude=tuple(self.declare_parameter(
                'exclude', [''], ParameterDescriptor(
                    type=sa, read_only=True,
                    description='regexes (full match) of topics not to record')).value),
            discovery_period_s=self._declare('discovery_period_s', d.discovery_period_s,
                                             'graph polling period for new topics [s]',
                                             between=(0.001, 60.0)),
            queue_depth=self._declare('queue_depth', d.queue_depth,
                                      'subscription queue depth [messages]',
                                      between=(1, 1_000_000)),
            take_period_s=self._declare('take_period_s', d.take_period_s,
                                        'take queued messages every this often [s]; 0 = one '
                                        'callback per message', between=(0.0, 1.0)),
        )
        writer = WriterConfig(
            compression=self._declare('compression', w.compression,
                                      "chunk compression: 'zstd' (level 3), 'lz4' or 'none'"),
            chunk_size=self._declare('chunk_size', w.chunk_size,
                                     'chunk size before compression [bytes]',
                                     between=(1024, 2**31 - 1)),
            chunk_max_age_s=self._declare('chunk_max_age_s', w.chunk_max_age_s,
                                          'close a chunk at this age [s]: bounds a crash loss',
                                          between=(0.001, 3600.0)),
            max_file_bytes=self._declare('max_file_bytes', w.max_file_bytes,
                                         'split files at this size [bytes]; 0 = never',
                                         between=(0, 2**62)),
            max_file_duration_s=self._declare('max_file_duration_s', w.max_file_duration_s,
                                              'split files at this log-time span [s]; 0 = never',
                                              between=(0.0, 1e9)),
            fsync=self._declare('fsync', w.fsync, 'fsync every chunk (power-loss safety)'),
        )
        return RecorderConfig(writer=writer, **values)

    def _run_metadata(self):
        cfg = self.config
        meta = {
            'run_name': self.run_name,
            'git_revision': _git_revision(),
            'hostname': socket.gethostname(),
            'started': datetime.datetime.now().astimezone().isoformat(timespec='seconds'),
            'ros_distro': os.environ.get('ROS_DISTRO', 'jazzy'),
            'command': ' '.join(sys.argv),
            'node': self.get_fully_qualified_name(),
        }
        for key, value in vars(cfg).items():
            if key != 'writer':
                meta[f'recorder.{key}'] = repr(value)
        for key, value in vars(cfg.writer).items():
            meta[f'recorder.writer.{key}'] = repr(value)
        return meta

    # -- discovery ---------------------------------------------------------------------------
    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._subs or name in self._skipped or not self._filter(name):
                continue
            if len(types) != 1:
                self._skipped.add(name)
                self.get_logger().error(f'not recording {name}: several types {types}')
                continue
            pubs = self.get_publishers_info_by_topic(name)
            if not pubs:
                continue  # subscribers only so far: QoS unknown; retried on the next poll
            self._subscribe(name, types[0], pubs)

    def _subscribe(self, name, type_name, pubs) -> None:
        try:
            cls = message_class(type_name)
            handle = self._writer.add_topic(
                name, type_name, dump_qos([qos_spec(p.qos_profile) for p in pubs]))
        except BagError as exc:
            self._skipped.add(name)
            self.get_logger().error(f'not recording {name}: {exc}')
            return
        reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
        latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self.config.queue_depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                        else DurabilityPolicy.VOLATILE))
        write = self._writer.write

        def on_message(data, info, _h=handle, _w=write):
            _w(_h, data, info['received_timestamp'], info['source_timestamp'],
               info['publication_sequence_number'] or 0)

        owner = self._sub_node if self._sub_node is not None else self
        sub = owner.create_subscription(cls, name, on_message, qos, raw=True)
        self._subs[name] = sub
        self._takes.append((sub, handle))
        self.get_logger().info(
            f'recording {name} [{type_name}] ({"reliable" if reliable else "best effort"})')

    def _take_all(self, limit: int = 100000) -> int:
        """Write every message queued on the (unspun) subscriptions; returns how many."""
        write = self._writer.write
        taken = 0
        progress = True
        while progress and taken < limit:
            progress = False
            for sub, handle in self._takes:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                while got is not None:
                    data, info = got
                    write(handle, data, info['received_timestamp'], info['source_timestamp'],
                          info['publication_sequence_number'] or 0)
                    taken += 1
                    progress = True
                    with sub.handle:
                        got = sub.handle.take_message(sub.msg_type, True)
        return taken

    # -- shutdown ----------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the bag (summary, metadata.yaml). Safe to call twice."""
        if self._writer is not None:
            self._writer.close()
            # after SIGINT the context is gone: a child logger prints without trying /rosout
            rclpy.logging.get_logger(f'{self.get_name()}.bag').info(
                f'closed {self.bag_dir}: {self._writer.message_count} messages on '
                f'{len(self._writer.topics)} topics in {len(self._writer.files)} file(s)')

    def destroy_node(self):
        """Finish the bag, then destroy the node."""
        if self._sub_node is not None:
            try:
                self._take_all()  # what arrived since the last tick
            except Exception as exc:  # the context may already be shut down
                self.get_logger().debug(f'final take skipped: {exc}')
            self._sub_node.destroy_node()
            self._sub_node = None
        else:
            for sub in list(self._subs.values()):
                self.destroy_subscription(sub)
        self._subs.clear()
        self._takes.clear()
        self.close()
        super().destroy_node()


def main(args=None):
    """Entry point of ``recorder``."""
    sys.exit(run_node(RecorderNode, args, input_errors=(BagError,)))
