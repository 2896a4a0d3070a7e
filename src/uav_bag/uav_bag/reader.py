"""Offline reading of bags: summary (:class:`BagInfo`) and messages by topic and time.

A bag is an ``.mcap`` file or a bag directory (``metadata.yaml`` plus files, or just files).
Finished files are read through their index with the mcap library; a file cut short (no
footer: the writer was killed) is scanned up to its last complete chunk instead, in file order.

``read_messages`` decodes with the ROS message classes (``rclpy.serialization``, imported only
when called, so importing this module keeps rclpy out); ``decode='dynamic'`` uses
``mcap_ros2``'s schema-driven decoder, which needs no ROS install. Pure Python otherwise.
"""
from dataclasses import dataclass
import glob
import importlib
import os
import re
from typing import Callable, Dict, Iterable, Iterator, List, Optional, Tuple

from uav_bag.errors import BagError, BagNotFoundError, CorruptBagError
from uav_bag.mcap_file import has_footer, open_for_read, scan, ScanResult


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag."""

    #: absolute topic name
    name: str
    #: ``pkg/msg/Type``
    type: str
    #: messages in the bag [1]
    message_count: int
    #: rosbag2's offered_qos_profiles YAML ('' if unknown)
    offered_qos_profiles: str = ''
    #: ``RIHS01_...`` type hash ('' if unknown)
    type_hash: str = ''


@dataclass(frozen=True)
class BagInfo:
    """Summary of a bag (all its files)."""

    #: what was opened (file or directory)
    path: str
    #: the MCAP files, in order
    files: Tuple[str, ...]
    #: messages, all topics [1]
    message_count: int
    #: first log time [ns] (0 if empty)
    start_ns: int
    #: last log time [ns] (0 if empty)
    end_ns: int
    #: topics by name
    topics: Dict[str, TopicInfo]
    #: MCAP metadata records by name (the last of each name wins)
    metadata: Dict[str, Dict[str, str]]
    #: True if every file was finished (footer and summary present)
    complete: bool
    #: bytes on disk, all files [bytes]
    size_bytes: int
    #: chunk compression seen ('zstd', 'lz4', 'none', '' if no chunk)
    compression: str = ''
    #: problems found while scanning unfinished files
    problems: Tuple[str, ...] = ()

    @property
    def duration_s(self) -> float:
        """Log-time span [s]."""
        return (self.end_ns - self.start_ns) * 1e-9


@dataclass(frozen=True)
class RawMessage:
    """A serialized message as stored: topic, type, times [ns], CDR bytes, sequence."""

    topic: str
    type: str
    log_time: int
    publish_time: int
    data: bytes
    sequence: int = 0


def _natural_key(path: str):
    return [int(p) if p.isdigit() else p for p in re.split(r'(\d+)', os.path.basename(path))]


def bag_files(path: str) -> List[str]:
    """Return the MCAP files of ``path`` (a file, or a bag directory), in recording order."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise BagNotFoundError(f'bag {path} does not exist')
    if not os.path.isdir(path):
        return [path]
    meta = os.path.join(path, 'metadata.yaml')
    if os.path.exists(meta):
        import yaml
        try:
            with open(meta, encoding='utf-8') as f:
                doc = yaml.safe_load(f)
            names = doc['rosbag2_bagfile_information']['relative_file_paths']
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise CorruptBagError(f'{meta} is not a rosbag2 metadata file ({exc})') from None
        files = [os.path.join(path, os.path.basename(n)) for n in names]
        extra = sorted(set(glob.glob(os.path.join(path, '*.mcap'))) - set(files),
                       key=_natural_key)
        missing = [f for f in files if not os.path.exists(f)]
        if missing:
            raise BagNotFoundError(f'{meta} lists files that do not exist: {missing}')
        return files + extra  # files written after the last metadata update (a crash)
    files = sorted(glob.glob(os.path.join(path, '*.mcap')), key=_natural_key)
    if not files:
        raise BagNotFoundError(f'bag directory {path} holds no .mcap file')
    return files


class _FileView:
    """One MCAP file: its schemas, channels, counts; messages through index or scan."""

    def __init__(self, path: str):
        self.path = path
        self.complete = has_footer(path)
        self.problem = ''
        self.compression = ''
        self.metadata: Dict[str, Dict[str, str]] = {}
        #: channel id -> (topic, type, qos yaml, type hash)
        self.channels: Dict[int, Tuple[str, str, str, str]] = {}
        #: type name -> schema text (ros2msg)
        self.schemas: Dict[str, str] = {}
        self.counts: Dict[int, int] = {}
        self.start_ns = 0
        self.end_ns = 0
        self.message_count = 0
        if self.complete:
            self._read_summary()
        else:
            self._scan_summary()

    def _adopt(self, schemas, channels) -> None:
        """Take the mcap Schema and Channel records (summary or scan: the same types)."""
        for schema in schemas.values():
            self.schemas.setdefault(schema.name, schema.data.decode('utf-8', 'replace'))
        for cid, ch in channels.items():
            schema = schemas.get(ch.schema_id)
            self.channels[cid] = (ch.topic, schema.name if schema else '',
                                  ch.metadata.get('offered_qos_profiles', ''),
                                  ch.metadata.get('topic_type_hash', ''))

    def _read_summary(self) -> None:
        from mcap.reader import make_reader
        try:
            with open_for_read(self.path) as f:
                reader = make_reader(f)
                summary = reader.get_summary()
                if summary is None:
                    raise CorruptBagError(f'{self.path} has a footer but no summary')
                self._adopt(summary.schemas, summary.channels)
                stats = summary.statistics
                if stats is not None:
                    self.counts = dict(stats.channel_message_counts)
                    self.message_count = stats.message_count
                    self.start_ns = stats.message_start_time
                    self.end_ns = stats.message_end_time
                if summary.chunk_indexes:
                    self.compression = summary.chunk_indexes[0].compression or 'none'
                for rec in reader.iter_metadata():
                    self.metadata[rec.name] = dict(rec.metadata)
        except BagError:
            raise
        except Exception as exc:  # the mcap library raises several types on damaged input
            raise CorruptBagError(f'cannot read the summary of {self.path}: {exc}') from None

    def _scan_summary(self) -> None:
        res = ScanResult(self.path)
        first = True
        for msg in scan(self.path, res):
            self.counts[msg.channel_id] = self.counts.get(msg.channel_id, 0) + 1
            if first:
                self.start_ns = self.end_ns = msg.log_time
                first = False
            else:
                self.start_ns = min(self.start_ns, msg.log_time)
                self.end_ns = max(self.end_ns, msg.log_time)
            self.message_count += 1
        self.problem = res.problem
        self.compression = res.compression
        self._adopt(res.schemas, res.channels)
        for name, data in res.metadata:
            self.metadata[name] = data

    def messages(self, topics: Optional[set], start_ns: Optional[int],
                 end_ns: Optional[int]) -> Iterator[RawMessage]:
        def wanted(topic: str, t: int) -> bool:
            return ((topics is None or topic in topics)
                    and (start_ns is None or t >= start_ns)
                    and (end_ns is None or t < end_ns))

        if self.complete:
            from mcap.reader import make_reader
            with open_for_read(self.path) as f:
                reader = make_reader(f)
                try:
                    it = reader.iter_messages(
                        topics=sorted(topics) if topics is not None else None,
                        starting_at=start_ns, ending_before=end_ns, log_time_order=True)
                    for schema, channel, msg in it:
                        yield RawMessage(channel.topic, schema.name if schema else '',
                                         msg.log_time, msg.publish_time, msg.data, msg.sequence)
                except BagError:
                    raise
                except Exception as exc:
                    raise CorruptBagError(f'cannot read messages of {self.path}: {exc}') from None
            return
        res = ScanResult(self.path)
        for msg in scan(self.path, res):
            ch = self.channels.get(msg.channel_id)
            if ch is None:
                ch = res.channels.get(msg.channel_id)
                if ch is None:
                    raise CorruptBagError(
                        f'{self.path}: message on channel {msg.channel_id} before its channel')
                schema = res.schemas.get(ch.schema_id)
                ch = (ch.topic, schema.name if schema else '', '', '')
            if wanted(ch[0], msg.log_time):
                yield RawMessage(ch[0], ch[1], msg.log_time, msg.publish_time, msg.data,
                                 msg.sequence)


class BagReader:
    """Read a bag (file or directory): :meth:`info`, :meth:`raw_messages`, :meth:`messages`."""

    def __init__(self, path: str):
        self.path = os.fspath(path)
        self._views = [_FileView(p) for p in bag_files(self.path)]

    def info(self) -> BagInfo:
        """Totals over all files."""
        topics: Dict[str, List] = {}
        metadata: Dict[str, Dict[str, str]] = {}
        problems = []
        for v in self._views:
            for cid, (topic, type_name, qos, type_hash) in v.channels.items():
                entry = topics.setdefault(topic, [type_name, 0, qos, type_hash])
                entry[1] += v.counts.get(cid, 0)
            metadata.update(v.metadata)
            if v.problem:
                problems.append(f'{v.path}: {v.problem}')
        counted = [v for v in self._views if v.message_count]
        return BagInfo(
            path=self.path, files=tuple(v.path for v in self._views),
            message_count=sum(v.message_count for v in self._views),
            start_ns=min((v.start_ns for v in counted), default=0),
            end_ns=max((v.end_ns for v in counted), default=0),
            topics={n: TopicInfo(n, e[0], e[1], e[2], e[3]) for n, e in sorted(topics.items())},
            metadata=metadata, complete=all(v.complete for v in self._views),
            size_bytes=sum(os.path.getsize(v.path) for v in self._views),
            compression=next((v.compression for v in self._views if v.compression), ''),
            problems=tuple(problems))

    def raw_messages(self, topics: Optional[Iterable[str]] = None,
                     start_ns: Optional[int] = None,
                     end_ns: Optional[int] = None) -> Iterator[RawMessage]:
        """Yield serialized messages, ``start_ns <= log_time < end_ns``, on ``topics`` (None: all).

        Log-time order within each finished file; file order within an unfinished one.
        """
        wanted = set(topics) if topics is not None else None
        for v in self._views:
            if v.message_count and (
                    (start_ns is not None and v.end_ns < start_ns)
                    or (end_ns is not None and v.start_ns >= end_ns)):
                continue
            yield from v.messages(wanted, start_ns, end_ns)

    def schema_text(self, type_name: str) -> str:
        """Return the stored ``ros2msg`` definition of ``type_name`` (BagError if none)."""
        for v in self._views:
            if type_name in v.schemas:
                return v.schemas[type_name]
        raise BagError(f'bag {self.path} holds no schema for {type_name}')

    def messages(self, topics: Optional[Iterable[str]] = None, start_ns: Optional[int] = None,
                 end_ns: Optional[int] = None, decode: str = 'ros'):
        """Yield decoded ``(topic, msg, log_time_ns)`` tuples; see :func:`read_messages`."""
        decoder = make_decoder(decode, self)
        for raw in self.raw_messages(topics, start_ns, end_ns):
            yield raw.topic, decoder(raw), raw.log_time


def message_class(type_name: str):
    """Return the Python class of ``pkg/msg/Type`` (``from pkg.msg import Type``)."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise BagError(f'message type name {type_name!r} is not of the form pkg/msg/Type')
    try:
        module = importlib.import_module(f'{parts[0]}.{parts[1]}')
        return getattr(module, parts[2])
    except (ImportError, AttributeError):
        raise BagError(f'message type {type_name} is not importable as '
                       f'{parts[0]}.{parts[1]}.{parts[2]}; is its package built and '
                       'sourced?') from None


def make_decoder(decode: str,
                 reader: Optional[BagReader] = None) -> Callable[[RawMessage], object]:
    """Return a function RawMessage -> decoded message. ``decode``: 'ros', 'dynamic' or 'raw'."""
    if decode == 'raw':
        return lambda raw: raw.data
    if decode == 'ros':
        from rclpy.serialization import deserialize_message
        classes: Dict[str, type] = {}

        def ros(raw: RawMessage):
            cls = classes.get(raw.type)
            if cls is None:
                cls = classes[raw.type] = message_class(raw.type)
            try:
                return deserialize_message(raw.data, cls)
            except Exception as exc:
                raise CorruptBagError(f'message on {raw.topic} at {raw.log_time} ns does not '
                                      f'deserialize as {raw.type}: {exc}') from None
        return ros
    if decode == 'dynamic':
        from mcap.records import Schema
        from mcap_ros2.decoder import DecoderFactory     # the public decoder of mcap_ros2
        if reader is None:
            raise ValueError("decode='dynamic' needs the reader that holds the schemas")
        decoders: Dict[str, Callable] = {}
        factory = DecoderFactory()

        def dynamic(raw: RawMessage):
            fn = decoders.get(raw.type)
            if fn is None:
                schema = Schema(id=len(decoders) + 1, name=raw.type, encoding='ros2msg',
                                data=reader.schema_text(raw.type).encode())
                fn = decoders[raw.type] = factory.decoder_for('cdr', schema)
            return fn(raw.data)
        return dynamic
    raise ValueError(f"decode {decode!r} is not one of 'ros', 'dynamic', 'raw'")


def read_messages(path: str, topics: Optional[Iterable[str]] = None,
                  start_ns: Optional[int] = None, end_ns: Optional[int] = None,
                  decode: str = 'ros') -> Iterator[Tuple[str, object, int]]:
    """Iterate ``(topic, msg, log_time_ns)`` of a bag, ``start_ns <= log_time < end_ns``.

    ``path``: an ``.mcap`` file or a bag directory. ``topics``: absolute names (None = all).
    ``decode``: 'ros' (ROS message classes), 'dynamic' (mcap_ros2, from the stored schema),
    'raw' (the CDR bytes). Missing or corrupt bags raise :class:`BagError` naming the file.
    """
    return BagReader(path).messages(topics, start_ns, end_ns, decode)


def bag_info(path: str) -> BagInfo:
    """Return the :class:`BagInfo` of a bag file or directory."""
    return BagReader(path).info()


__all__ = ['BagInfo', 'BagReader', 'RawMessage', 'TopicInfo', 'bag_files', 'bag_info',
           'make_decoder', 'message_class', 'read_messages']
