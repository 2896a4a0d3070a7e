"""A rosbag2-compatible bag: a directory ``<run>/`` of MCAP files plus ``metadata.yaml``.

Layout as ``ros2 bag record -s mcap`` writes it: every file has the ``ros2`` profile, one schema
per type (encoding ``ros2msg``, full name ``pkg/msg/Type``, the concatenated definition text),
one channel per topic (encoding ``cdr``, metadata ``offered_qos_profiles`` and
``topic_type_hash``), and at close a ``rosbag2`` metadata record holding ``serialized_metadata``;
the directory gets ``metadata.yaml`` (version 9). Departure from rosbag2's file names
(``<run>_0.mcap``): the first file is ``<run>.mcap`` (bags/<run>/<run>.mcap), later splits are
``<run>_1.mcap``, ``<run>_2.mcap``...; ``metadata.yaml`` lists them, so ``ros2 bag`` does not mind.
Pure Python; never imports rclpy.
"""
from dataclasses import dataclass, field
import os
from typing import Dict, List, Optional

from uav_bag.errors import BagWriteError
from uav_bag.mcap_file import COMPRESSIONS, McapFileWriter
from uav_bag.msgdef import default_definitions, MessageDefinitions

#: rosbag2 metadata version written (Jazzy)
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
LIBRARY = 'uav_bag 0.1.0 (rosbag2_storage_mcap layout)'


@dataclass(frozen=True)
class WriterConfig:
    """How bag files are written."""

    #: chunk compression: 'zstd' (the mcap library's level, 3), 'lz4' or 'none'
    compression: str = 'zstd'
    #: close a chunk when its uncompressed size reaches this [bytes]; rosbag2's default 768 KiB
    chunk_size: int = 786432
    #: close a chunk when it is this old [s, wall clock]: bounds what a SIGKILL loses
    chunk_max_age_s: float = 1.0
    #: start a new file when the current one reaches this size [bytes]; 0 = never
    max_file_bytes: int = 0
    #: start a new file when the current one spans this much log time [s]; 0 = never
    max_file_duration_s: float = 0.0
    #: fsync every chunk (power-loss safety; SIGKILL safety does not need it)
    fsync: bool = False

    def __post_init__(self):
        """Check ranges; a bad value raises ValueError naming the field and value."""
        if self.compression not in COMPRESSIONS:
            raise ValueError(f'compression {self.compression!r} is not one of {COMPRESSIONS}')
        if self.chunk_size < 1024:
            raise ValueError(f'chunk_size {self.chunk_size} B is below 1024 B')
        if self.chunk_max_age_s <= 0:
            raise ValueError(f'chunk_max_age_s {self.chunk_max_age_s} s must be > 0')
        if self.max_file_bytes < 0 or self.max_file_duration_s < 0:
            raise ValueError(f'max_file_bytes {self.max_file_bytes} and max_file_duration_s '
                             f'{self.max_file_duration_s} must be >= 0 (0 = no split)')


@dataclass
class TopicEntry:
    """A topic of a bag: name, type, offered QoS YAML, type hash, message count."""

    name: str
    type: str
    offered_qos_profiles: str = ''
    type_hash: str = ''
    message_count: int = 0


@dataclass
class FileEntry:
    """One MCAP file of a bag and its totals (times [ns, log time])."""

    path: str
    message_count: int = 0
    start_ns: int = 0
    end_ns: int = 0
    topic_counts: Dict[str, int] = field(default_factory=dict)


def bag_metadata(files: List[FileEntry], topics: List[TopicEntry],
                 custom_data: Optional[Dict[str, str]] = None) -> dict:
    """Return the ``rosbag2_bagfile_information`` map of ``metadata.yaml`` (version 9)."""
    import yaml
    counted = [f for f in files if f.message_count]
    start = min((f.start_ns for f in counted), default=0)
    end = max((f.end_ns for f in counted), default=0)
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.message_count for f in files),
        'topics_with_message_count': [{
            'topic_metadata': {
                'name': t.name,
                'type': t.type,
                'serialization_format': 'cdr',
                'offered_qos_profiles': yaml.safe_load(t.offered_qos_profiles or '[]') or [],
                'type_description_hash': t.type_hash,
            },
            'message_count': t.message_count,
        } for t in topics],
        # chunk compression is internal to the MCAP storage: rosbag2 reports none here
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [os.path.basename(f.path) for f in files],
        'files': [{
            'path': os.path.basename(f.path),
            'starting_time': {'nanoseconds_since_epoch': f.start_ns},
            'duration': {'nanoseconds': f.end_ns - f.start_ns},
            'message_count': f.message_count,
        } for f in files],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }


def dump_metadata_yaml(info: dict) -> str:
    """``metadata.yaml`` text for a ``rosbag2_bagfile_information`` map."""
    import yaml
    return yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False,
                          default_flow_style=False)


def write_metadata_yaml(directory: str, info: dict) -> str:
    """Atomically (re)write ``directory/metadata.yaml``; returns its path."""
    path = os.path.join(directory, 'metadata.yaml')
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as f:
        f.write(dump_metadata_yaml(info))
    os.replace(tmp, path)
    return path


class BagWriter:
    """Writes a bag directory ``<directory>/`` with files ``<run>.mcap``, ``<run>_1.mcap``...

    ``run_metadata`` (string map: config, git revision...) is written as an MCAP Metadata
    record named ``uav_run`` at the start of every file (so it survives a crash) and as the
    bag's ``custom_data``. Use :meth:`add_topic` once per topic, then :meth:`write`.
    """

    RUN_METADATA_NAME = 'uav_run'

    def __init__(self, directory: str, run_name: str, config: WriterConfig = WriterConfig(),
                 run_metadata: Optional[Dict[str, str]] = None,
                 definitions: Optional[MessageDefinitions] = None, append: bool = False):
        """Open the bag; ``append``: continue a bag already in ``directory`` (a resumed run).

        Appending never touches the files there: their messages are counted (an unfinished
        file of a killed recorder is scanned record by record), a new file ``<run>_<n>.mcap``
        is opened after them and ``metadata.yaml`` lists them all. Without ``append`` a
        directory that already holds a bag is refused.
        """
        if not run_name or '/' in run_name or run_name in ('.', '..'):
            raise ValueError(f'run name {run_name!r} must be a non-empty file name')
        existing = os.path.exists(directory) and any(
            n.endswith('.mcap') for n in os.listdir(directory))
        if not append and (existing or os.path.exists(os.path.join(directory, 'metadata.yaml'))):
            raise BagWriteError(f'bag directory {directory} already holds a bag; '
                                'choose another run name (or append to it)')
        os.makedirs(directory, exist_ok=True)
        self.directory = directory
        self.run_name = run_name
        self.config = config
        self.run_metadata = {str(k): str(v) for k, v in (run_metadata or {}).items()}
        self._defs = definitions or default_definitions()
        self._topics: List[TopicEntry] = []
        self._by_name: Dict[str, int] = {}
        self._schemas: Dict[str, bytes] = {}
        self._files: List[FileEntry] = []
        self._file: Optional[McapFileWriter] = None
        self._channel_of: List[int] = []      # topic handle -> channel id in the current file
        self._max_dur_ns = int(config.max_file_duration_s * 1e9)
        self.appended_files = 0
        """Files of an earlier recording this bag continues (``append``)."""
        if existing:
            self._adopt()
        self._open_file()
        for entry in self._topics:          # the earlier topics, registered in the new file
            self._channel_of.append(self._register(entry))

    # -- topics ------------------------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, offered_qos_profiles: str = '',
                  type_hash: Optional[str] = None) -> int:
        """Register a topic; returns the handle to :meth:`write` with.

        The definition is resolved at once (raises DefinitionNotFoundError naming the type if
        its .msg is not found). ``type_hash`` defaults to the rosidl hash of the type.
        """
        if name in self._by_name:
            known = self._topics[self._by_name[name]]
            if known.type != type_name:
                raise BagWriteError(f'topic {name} is already recorded as {known.type}, '
                                    f'cannot add it again as {type_name}')
            return self._by_name[name]
        if type_name not in self._schemas:
            self._schemas[type_name] = self._defs.full_text(type_name).encode('utf-8')
        entry = TopicEntry(name, type_name, offered_qos_profiles,
                           self._defs.type_hash(type_name) if type_hash is None else type_hash)
        handle = len(self._topics)
        self._topics.append(entry)
        self._by_name[name] = handle
        self._channel_of.append(self._register(entry))
        return handle

    def handle(self, name: str) -> Optional[int]:
        """Return the handle of a registered topic, or None."""
        return self._by_name.get(name)

    @property
    def topics(self) -> List[TopicEntry]:
        """Registered topics with their message counts (all files)."""
        return list(self._topics)

    # -- messages ----------------------------------------------------------------------------
    def write(self, handle: int, data: bytes, log_time: int, publish_time: int = 0,
              sequence: int = 0) -> None:
        """Write one serialized (CDR) message of topic ``handle``; times [ns]."""
        f = self._file
        if f is None:
            raise BagWriteError(f'bag {self.directory} is closed')
        entry = self._files[-1]
        if self._max_dur_ns and entry.message_count and \
                log_time - entry.start_ns >= self._max_dur_ns:
            self.split()
            f = self._file
            entry = self._files[-1]
        f.write(self._channel_of[handle], log_time, publish_time or log_time, data, sequence)
        topic = self._topics[handle]
        topic.message_count += 1
        if entry.message_count == 0:
            entry.start_ns = entry.end_ns = log_time
        elif log_time > entry.end_ns:
            entry.end_ns = log_time
        elif log_time < entry.start_ns:
            entry.start_ns = log_time
        entry.message_count += 1
        entry.topic_counts[topic.name] = entry.topic_counts.get(topic.name, 0) + 1
        if self.config.max_file_bytes and f.size >= self.config.max_file_bytes:
            self.split()

    def tick(self) -> None:
        """Close the open chunk if it is older than ``chunk_max_age_s`` (call on a timer)."""
        if self._file is not None:
            self._file.flush_if_due()

    def flush(self) -> None:
        """Close the open chunk now (everything written so far survives a SIGKILL)."""
        if self._file is not None:
            self._file.flush_chunk()

    def split(self) -> None:
        """Finish the current file and continue in a new one."""
        self._close_file()
        self._open_file()
        self._channel_of = [self._register(t) for t in self._topics]

    @property
    def files(self) -> List[str]:
        """Paths of the files written so far (the last one open until :meth:`close`)."""
        return [f.path for f in self._files]

    @property
    def message_count(self) -> int:
        """Messages written, all files."""
        return sum(f.message_count for f in self._files)

    @property
    def bytes_written(self) -> int:
        """Bytes in all files so far, the open chunk counted uncompressed [bytes]."""
        done = sum(os.path.getsize(f.path) for f in self._files[:-1])
        return done + (self._file.size if self._file is not None else 0)

    def close(self) -> None:
        """Finish the last file (summary, footer) and write ``metadata.yaml``."""
        if self._file is None:
            return
        self._close_file()
        write_metadata_yaml(self.directory, self._info())

    # -- internals ---------------------------------------------------------------------------
    def _info(self) -> dict:
        return bag_metadata(self._files, self._topics, self.run_metadata)

    def _adopt(self) -> None:
        from uav_bag.repair import scan_directory
        files, topics, _ = scan_directory(self.directory)
        self._files = files
        self.appended_files = len(files)
        for t in topics:
            if t.type not in self._schemas:
                self._schemas[t.type] = self._defs.full_text(t.type).encode('utf-8')
            self._by_name[t.name] = len(self._topics)
            self._topics.append(t)

    def _open_file(self) -> None:
        index = len(self._files)
        name = f'{self.run_name}.mcap' if index == 0 else f'{self.run_name}_{index}.mcap'
        path = os.path.join(self.directory, name)
        while os.path.exists(path):        # never overwrite a file of the bag
            index += 1
            path = os.path.join(self.directory, f'{self.run_name}_{index}.mcap')
        cfg = self.config
        self._file = McapFileWriter(path, compression=cfg.compression, chunk_size=cfg.chunk_size,
                                    chunk_max_age_s=cfg.chunk_max_age_s, library=LIBRARY,
                                    fsync=cfg.fsync)
        self._files.append(FileEntry(path))
        self._file_schema_ids: Dict[str, int] = {}
        if self.run_metadata:
            self._file.add_metadata(self.RUN_METADATA_NAME, self.run_metadata)

    def _register(self, entry: TopicEntry) -> int:
        f = self._file
        sid = self._file_schema_ids.get(entry.type)
        if sid is None:
            sid = f.add_schema(entry.type, 'ros2msg', self._schemas[entry.type])
            self._file_schema_ids[entry.type] = sid
        return f.add_channel(entry.name, sid, 'cdr', {
            'offered_qos_profiles': entry.offered_qos_profiles,
            'topic_type_hash': entry.type_hash,
        })

    def _close_file(self) -> None:
        import yaml
        fe = self._files[-1]
        topics = [TopicEntry(t.name, t.type, t.offered_qos_profiles, t.type_hash,
                             fe.topic_counts.get(t.name, 0)) for t in self._topics]
        info = bag_metadata([fe], topics, self.run_metadata)
        serialized = yaml.safe_dump(info, sort_keys=False, default_flow_style=False)
        self._file.close({'rosbag2': {'serialized_metadata': serialized}})
        self._file = None
