"""Player node: publishes a bag's serialized messages onto the graph.

Paced at the recorded log-time rate times ``rate``, or (``rate`` 0) as fast as subscribers
take them: every publisher is reliable and waits until all matched subscribers acknowledged
the previous ``queue_depth / 2`` messages of its topic (a subscriber needs that depth to miss
nothing). Topics are filtered by regex and renamed by ``remap``; ``clock_mode`` decides what
happens to ``/clock``. The message class comes from the schema name
(``pkg/msg/Type`` -> ``from pkg.msg import Type``); payloads are published as bytes, never
deserialized. Exits when the bag is played (unless ``loop``). While it plays, a background
thread spins the node, so its parameter services answer (``ros2 param list /player``).
"""
import sys
import threading
import time

from rcl_interfaces.msg import ParameterType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from uav_bag.config import parse_remaps, PlaybackClock, PlayerConfig, TopicFilter
from uav_bag.errors import BagError
from uav_bag.qos_yaml import parse_qos
from uav_bag.reader import BagReader, message_class
from uav_common import topics
from uav_common.node_main import described, reject_unknown_parameters, run_node
from uav_common.qos import clock_qos


class PlayerNode(Node):
    """Plays the bag named by parameter ``bag``; see the module docstring."""

    def __init__(self):
        super().__init__('player')
        self.config = self._read_config()
        reject_unknown_parameters(self)
        cfg = self.config
        if not cfg.bag:
            raise ValueError("parameter 'bag' (bag file or directory to play) is required")
        self._reader = BagReader(cfg.bag)
        self.info = self._reader.info()
        selected = TopicFilter(cfg.include, cfg.exclude)
        self._pubs = {}
        for name, topic in self.info.topics.items():
            if not selected(name) or (name == topics.CLOCK and cfg.clock_mode != 'bag'):
                continue
            self._pubs[name] = self.create_publisher(message_class(topic.type),
                                                     cfg.remap.get(name, name),
                                                     self._qos(topic.offered_qos_profiles))
        self._clock_pub = None
        if cfg.clock_mode == 'log_time':
            from rosgraph_msgs.msg import Clock
            self._clock_msg = Clock()
            self._clock_pub = self.create_publisher(Clock, topics.CLOCK, clock_qos())
        self.played = 0
        self.get_logger().info(
            f'playing {cfg.bag}: {self.info.message_count} messages, {len(self._pubs)} of '
            f'{len(self.info.topics)} topics, rate {cfg.rate or "max"}')

    def _read_config(self) -> PlayerConfig:
        d = PlayerConfig()
        sa = ParameterType.PARAMETER_STRING_ARRAY

        def p(name, default, description, between=None, **kw):
            return self.declare_parameter(name, default, described(
                description, default, between, **kw)).value

        return PlayerConfig(
            bag=p('bag', d.bag, 'bag file or directory to play'),
            rate=p('rate', d.rate, 'speed factor on recorded time; 0 = as fast as subscribers '
                   'acknowledge', between=(0.0, 1000.0)),
            include=tuple(p('include', [''], 'regexes (full match) of topics to play', type=sa)),
            exclude=tuple(p('exclude', [''], 'regexes (full match) of topics not to play',
                            type=sa)),
            remap=parse_remaps(p('remap', [''], "renames '/from:=/to'", type=sa)),
            clock_mode=p('clock_mode', d.clock_mode,
                         "'bag' replays recorded /clock, 'none' drops it, 'log_time' publishes "
                         '/clock from log times'),
            loop=p('loop', d.loop, 'play again from the start at the end'),
            wait_for_subscribers=p('wait_for_subscribers', d.wait_for_subscribers,
                                   'wait for a subscriber on every played topic first'),
            wait_timeout_s=p('wait_timeout_s', d.wait_timeout_s,
                             'longest wait for subscribers [s]', between=(0.0, 3600.0)),
            queue_depth=p('queue_depth', d.queue_depth, 'publisher queue depth [messages]',
                          between=(1, 1_000_000)),
            ack_timeout_s=p('ack_timeout_s', d.ack_timeout_s,
                            'rate 0: longest wait for one acknowledgement [s]',
                            between=(0.001, 3600.0)),
        )

    def _qos(self, offered: str) -> QoSProfile:
        # as rosbag2's adapt_offer_to_recorded_offers: reuse the recorded reliability and
        # durability; rate 0 needs acknowledgements, hence reliable.
        reliable, latched = True, False
        try:
            profiles = parse_qos(offered)
        except ValueError as exc:
            self.get_logger().warning(f'recorded QoS unreadable ({exc}); using reliable')
            profiles = []
        if profiles and self.config.rate > 0:
            reliable = all(q.reliability == 'reliable' for q in profiles)
        if profiles:
            latched = all(q.durability == 'transient_local' for q in profiles)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self.config.queue_depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                        else DurabilityPolicy.VOLATILE))

    def _sleep_until(self, wall_ns: int) -> bool:
        import rclpy
        while True:
            left = wall_ns - time.monotonic_ns()
            if left <= 0:
                return True
            if not rclpy.ok(context=self.context):
                return False
            time.sleep(min(left * 1e-9, 0.05))

    def wait_for_subscribers(self) -> None:
        """Wait until every publisher has a subscriber, at most ``wait_timeout_s``."""
        import rclpy
        deadline = time.monotonic() + self.config.wait_timeout_s
        while rclpy.ok(context=self.context) and time.monotonic() < deadline:
            if all(pub.get_subscription_count() > 0 for pub in self._pubs.values()):
                return
            time.sleep(0.02)
        lonely = [n for n, pub in self._pubs.items() if pub.get_subscription_count() == 0]
        if lonely:
            self.get_logger().info(f'no subscriber after {self.config.wait_timeout_s} s on '
                                   f'{lonely}; playing anyway')

    def play(self) -> None:
        """Play the bag (``loop``: forever); returns when done or on shutdown.

        The node's services (parameters, type description) are served meanwhile by an
        executor on a thread of its own; the playback itself publishes from this thread.
        """
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)
        done = threading.Event()
        server = threading.Thread(target=self._serve, args=(executor, done), daemon=True,
                                  name='player-services')
        server.start()
        try:
            self._play()
        finally:
            done.set()
            server.join(timeout=5.0)
            executor.remove_node(self)
            executor.shutdown(timeout_sec=0.0)

    def _serve(self, executor, done) -> None:
        import rclpy
        from rclpy.executors import ExternalShutdownException
        from uav_common.node_main import is_shutdown_error
        while not done.is_set() and rclpy.ok(context=self.context):
            try:
                executor.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:     # Ctrl-C while it waited: the stop itself
                return
            except Exception as exc:  # noqa: BLE001 - the stop itself, else said and ended
                if not is_shutdown_error(exc, rclpy.ok(context=self.context)):
                    self.get_logger().error(f'parameter services stopped: {exc!r}')
                return

    def _play(self) -> None:
        import rclpy
        cfg = self.config
        if cfg.wait_for_subscribers:
            self.wait_for_subscribers()
        ack = Duration(seconds=cfg.ack_timeout_s)
        # rate 0: a reliable KEEP_LAST writer forgets what is not acknowledged once `depth`
        # newer samples exist, so each publisher waits for acknowledgements every depth / 2
        # messages. (Waiting per message is not an option: Fast DDS acknowledges on its
        # heartbeat period, about a second.)
        window = max(1, cfg.queue_depth // 2)
        unacked = {name: 0 for name in self._pubs}
        while rclpy.ok(context=self.context):
            clock = None
            for raw in self._reader.raw_messages(topics=list(self._pubs)):
                if cfg.rate > 0:
                    if clock is None:
                        clock = PlaybackClock(cfg.rate, raw.log_time, time.monotonic_ns())
                    if not self._sleep_until(clock.due_wall_ns(raw.log_time)):
                        return
                elif not rclpy.ok(context=self.context):
                    return
                if self._clock_pub is not None:
                    stamp = self._clock_msg.clock
                    stamp.sec, stamp.nanosec = divmod(raw.log_time, 1_000_000_000)
                    self._clock_pub.publish(self._clock_msg)
                pub = self._pubs[raw.topic]
                pub.publish(raw.data)
                self.played += 1
                if cfg.rate == 0:
                    unacked[raw.topic] += 1
                    if unacked[raw.topic] >= window:
                        unacked[raw.topic] = 0
                        if not pub.wait_for_all_acked(ack):
                            self.get_logger().warning(
                                f'{raw.topic}: not acknowledged within {cfg.ack_timeout_s} s',
                                throttle_duration_sec=5.0)
            if not cfg.loop:
                break
        for pub in self._pubs.values():  # let reliable subscribers get the tail
            pub.wait_for_all_acked(ack)
        self.get_logger().info(f'playback finished: {self.played} messages')


def main(args=None):
    """Entry point of ``player``."""
    sys.exit(run_node(PlayerNode, args, spin=lambda node: node.play(),
                      input_errors=(BagError,)))
