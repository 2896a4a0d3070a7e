"""Typed configs of the recorder and the player, and their pure helpers (filters, pacing).

Pure Python; never imports rclpy. The nodes build these from declared ROS parameters.
"""
from dataclasses import dataclass, field
import os

import re
import time
from typing import Dict, Optional, Sequence, Tuple

from uav_bag.writer import WriterConfig


class TopicFilter:
    """Include/exclude regular expressions on absolute topic names (full match, as rosbag2).

    No include pattern means every topic; an exclude match always wins.
    """

    def __init__(self, include: Sequence[str] = (), exclude: Sequence[str] = ()):
        self.include = tuple(self._compile(p, 'include') for p in include if p)
        self.exclude = tuple(self._compile(p, 'exclude') for p in exclude if p)

    @staticmethod
    def _compile(pattern: str, kind: str):
        try:
            return re.compile(pattern)
        except re.error as exc:
            raise ValueError(f'{kind} pattern {pattern!r} is not a regular expression: {exc}') \
                from None

    def __call__(self, topic: str) -> bool:
        """Tell whether ``topic`` is selected."""
        if any(p.fullmatch(topic) for p in self.exclude):
            return False
        return not self.include or any(p.fullmatch(topic) for p in self.include)


def default_output_dir() -> str:
    """``$UAV_WS/bags`` if UAV_WS is set, else ``./bags``."""
    ws = os.environ.get('UAV_WS')
    return os.path.join(ws, 'bags') if ws else os.path.abspath('bags')


def default_run_name(now: Optional[float] = None) -> str:
    """``run_YYYYmmdd_HHMMSS`` of the local time."""
    return time.strftime('run_%Y%m%d_%H%M%S', time.localtime(now))


@dataclass(frozen=True)
class RecorderConfig:
    """Recorder node settings (ROS parameters of the same names)."""

    #: directory under which ``<run>/<run>.mcap`` is written; '' = $UAV_WS/bags or ./bags
    output_dir: str = ''
    #: run name (bag directory and file stem); '' = run_YYYYmmdd_HHMMSS
    run_name: str = ''
    #: continue a bag already in ``<output_dir>/<run>`` with a new file (a resumed run); else
    #: a directory that holds a bag is refused
    append: bool = False
    #: regexes (full match) of topics to record; empty = every topic
    include: Tuple[str, ...] = ()
    #: regexes (full match) of topics never recorded
    exclude: Tuple[str, ...] = ()
    #: how often the graph is polled for new topics [s]
    discovery_period_s: float = 0.1
    #: subscription queue depth [messages]: slack while the recorder is busy writing a chunk
    queue_depth: int = 1000
    #: take queued messages of every topic every this often [s] (subscriptions not spun, so
    #: no executor cycle per message); 0 = one subscription callback per message
    take_period_s: float = 0.01
    #: how the files are written (compression, chunking, splitting)
    writer: WriterConfig = field(default_factory=WriterConfig)

    def __post_init__(self):
        """Check ranges; raises ValueError naming the field."""
        if self.discovery_period_s <= 0:
            raise ValueError(f'discovery_period_s {self.discovery_period_s} s must be > 0')
        if not 0 <= self.take_period_s <= 1:
            raise ValueError(f'take_period_s {self.take_period_s} s not in [0, 1]')
        if self.queue_depth < 1:
            raise ValueError(f'queue_depth {self.queue_depth} must be >= 1')
        TopicFilter(self.include, self.exclude)  # validates the patterns


CLOCK_MODES = ('bag', 'none', 'log_time')


@dataclass(frozen=True)
class PlayerConfig:
    """Player node settings (ROS parameters of the same names)."""

    #: bag file or directory to play
    bag: str = ''
    #: playback speed factor on recorded log time; 0 = as fast as subscribers take them
    rate: float = 1.0
    #: regexes (full match) of recorded topics to play; empty = all
    include: Tuple[str, ...] = ()
    #: regexes (full match) of recorded topics not to play
    exclude: Tuple[str, ...] = ()
    #: topic renames, recorded name -> published name
    remap: Dict[str, str] = field(default_factory=dict)
    #: 'bag': replay the recorded /clock as any topic; 'none': drop it; 'log_time': drop it and
    #: publish /clock from the messages' log times (as ``ros2 bag play --clock``)
    clock_mode: str = 'bag'
    #: start again from the beginning at the end
    loop: bool = False
    #: wait for a subscriber on every played topic before starting (at most wait_timeout_s)
    wait_for_subscribers: bool = True
    #: longest wait for subscribers [s]
    wait_timeout_s: float = 5.0
    #: publisher queue depth [messages]
    queue_depth: int = 1000
    #: rate 0: longest wait for subscribers to acknowledge one message [s]
    ack_timeout_s: float = 5.0

    def __post_init__(self):
        """Check ranges; raises ValueError naming the field."""
        if self.rate < 0:
            raise ValueError(f'rate {self.rate} must be >= 0 (0 = as fast as possible)')
        if self.clock_mode not in CLOCK_MODES:
            raise ValueError(f'clock_mode {self.clock_mode!r} is not one of {CLOCK_MODES}')
        if self.queue_depth < 1 or self.wait_timeout_s < 0 or self.ack_timeout_s <= 0:
            raise ValueError(f'queue_depth {self.queue_depth} >= 1, wait_timeout_s '
                             f'{self.wait_timeout_s} >= 0, ack_timeout_s {self.ack_timeout_s} > 0')
        TopicFilter(self.include, self.exclude)


def parse_remaps(items: Sequence[str]) -> Dict[str, str]:
    """``['/a:=/b', ...]`` -> ``{'/a': '/b'}``; a malformed item raises ValueError naming it."""
    out = {}
    for item in items:
        if not item:
            continue
        src, sep, dst = item.partition(':=')
        if not sep or not src.startswith('/') or not dst.startswith('/'):
            raise ValueError(f"remap {item!r} is not of the form '/from:=/to'")
        out[src] = dst
    return out


class PlaybackClock:
    """Maps recorded log time to wall time at a rate factor (monotonic clock) [ns]."""

    def __init__(self, rate: float, first_log_ns: int, start_wall_ns: int):
        if rate <= 0:
            raise ValueError(f'PlaybackClock needs rate > 0, got {rate}')
        self.rate = rate
        self.first_log_ns = first_log_ns
        self.start_wall_ns = start_wall_ns

    def due_wall_ns(self, log_ns: int) -> int:
        """Monotonic wall time [ns] at which a message logged at ``log_ns`` is due."""
        return self.start_wall_ns + int((log_ns - self.first_log_ns) / self.rate)
