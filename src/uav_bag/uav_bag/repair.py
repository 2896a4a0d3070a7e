"""Repair of bags cut short (recorder killed) and re-indexing of bag directories.

:func:`repair` scans a file up to its last complete chunk and writes a new, finished file
with every message found (same schemas, channels and metadata) and a proper summary.
:func:`reindex` rewrites a directory's ``metadata.yaml`` from its files, as
``ros2 bag reindex`` does. Pure Python; never imports rclpy.
"""
from dataclasses import dataclass
import glob
import os
from typing import Dict, Optional

from uav_bag.errors import BagWriteError, CorruptBagError
from uav_bag.mcap_file import McapFileWriter, scan, ScanResult
from uav_bag.writer import (bag_metadata, BagWriter, FileEntry, LIBRARY, TopicEntry,
                            write_metadata_yaml)


@dataclass(frozen=True)
class RepairReport:
    """What :func:`repair` did."""

    #: the damaged input
    source: str
    #: the finished file written
    output: str
    #: messages recovered [1]
    messages: int
    #: complete chunks recovered [1]
    chunks: int
    #: bytes of the input after its last complete record (lost) [bytes]
    lost_bytes: int
    #: True if the input was already finished (it is rewritten anyway)
    was_complete: bool
    #: why the input's scan stopped ('' if it reached the footer)
    problem: str
    #: the original, kept when repairing in place ('' otherwise)
    backup: str = ''


def repair(source: str, output: Optional[str] = None, in_place: bool = False,
           compression: str = 'zstd') -> RepairReport:
    """Write a finished copy of ``source`` holding every complete message.

    ``output`` defaults to ``<source stem>.repaired.mcap``; with ``in_place`` the repaired file
    replaces ``source`` (the original is kept as ``<source>.bak``) and the directory's
    ``metadata.yaml`` is rewritten. Raises BagNotFoundError / CorruptBagError naming the file.
    """
    source = os.fspath(source)
    if in_place and output is not None:
        raise ValueError('give either output or in_place, not both')
    if output is None:
        stem = source[:-5] if source.endswith('.mcap') else source
        output = stem + ('.repairing.mcap' if in_place else '.repaired.mcap')
    if os.path.exists(output):
        raise BagWriteError(f'repair output {output} already exists')
    res = ScanResult(source)
    messages = scan(source, res)
    first = next(messages, None)  # validates the magic before creating the output
    writer = McapFileWriter(output, compression=compression, library=LIBRARY,
                            chunk_max_age_s=1e9)
    schema_ids: Dict[int, int] = {}
    channel_ids: Dict[int, int] = {}
    counts: Dict[int, int] = {}
    count = 0
    start = end = 0
    written_meta = 0

    def emit(msg):
        nonlocal count, start, end, written_meta
        while written_meta < len(res.metadata):
            name, data = res.metadata[written_meta]
            written_meta += 1
            if name != 'rosbag2':  # regenerated below with the true counts
                writer.add_metadata(name, data)
        cid = channel_ids.get(msg.channel_id)
        if cid is None:
            ch = res.channels.get(msg.channel_id)
            if ch is None:
                raise CorruptBagError(f'{source}: message on channel {msg.channel_id} '
                                      'that was never defined')
            sid = schema_ids.get(ch.schema_id)
            if sid is None:
                schema = res.schemas.get(ch.schema_id)
                if schema is None:
                    raise CorruptBagError(f'{source}: channel {ch.topic} names schema '
                                          f'{ch.schema_id} that was never defined')
                sid = schema_ids[ch.schema_id] = writer.add_schema(
                    schema.name, schema.encoding, schema.data)
            cid = channel_ids[msg.channel_id] = writer.add_channel(
                ch.topic, sid, ch.message_encoding, ch.metadata)
        writer.write(cid, msg.log_time, msg.publish_time, msg.data, msg.sequence)
        counts[msg.channel_id] = counts.get(msg.channel_id, 0) + 1
        if count == 0:
            start = end = msg.log_time
        else:
            start = min(start, msg.log_time)
            end = max(end, msg.log_time)
        count += 1

    try:
        if first is not None:
            emit(first)
            for msg in messages:
                emit(msg)
        for name, data in res.metadata[written_meta:]:
            if name != 'rosbag2':
                writer.add_metadata(name, data)
        # channels defined but never used still belong to the bag (rosbag2 lists them)
        for old_id, ch in sorted(res.channels.items()):
            if old_id not in channel_ids and ch.schema_id in res.schemas:
                sid = schema_ids.get(ch.schema_id)
                if sid is None:
                    s = res.schemas[ch.schema_id]
                    sid = schema_ids[ch.schema_id] = writer.add_schema(s.name, s.encoding,
                                                                       s.data)
                channel_ids[old_id] = writer.add_channel(ch.topic, sid, ch.message_encoding,
                                                         ch.metadata)
        import yaml
        topics = []
        for old_id, ch in sorted(res.channels.items()):
            schema = res.schemas.get(ch.schema_id)
            topics.append(TopicEntry(ch.topic, schema.name if schema else '',
                                     ch.metadata.get('offered_qos_profiles', ''),
                                     ch.metadata.get('topic_type_hash', ''),
                                     counts.get(old_id, 0)))
        custom = dict(next((d for n, d in res.metadata if n == BagWriter.RUN_METADATA_NAME), {}))
        info = bag_metadata([FileEntry(output, count, start, end)], topics, custom)
        writer.close({'rosbag2': {'serialized_metadata': yaml.safe_dump(info, sort_keys=False)}})
    except BaseException:
        writer.close()
        os.unlink(output)
        raise
    backup = ''
    final = output
    if in_place:
        backup = source + '.bak'
        os.replace(source, backup)
        os.replace(output, source)
        final = source
        reindex(os.path.dirname(os.path.abspath(source)))
    return RepairReport(source, final, count, res.chunks, res.trailing_bytes, res.complete,
                        res.problem, backup)


def scan_directory(directory: str):
    """Scan every MCAP file of a bag directory, ignoring its ``metadata.yaml``.

    Returns (file entries, topic entries, run metadata), files in recording order (``<run>.mcap``,
    ``<run>_1.mcap``, ...); unfinished files (a crash) are scanned record by record.
    """
    from uav_bag.reader import _FileView, _natural_key
    if not os.path.isdir(directory):
        raise CorruptBagError(f'{directory} is not a bag directory')
    paths = sorted(glob.glob(os.path.join(directory, '*.mcap')), key=_natural_key)
    if not paths:
        raise CorruptBagError(f'bag directory {directory} holds no .mcap file')
    entries = []
    topics: Dict[str, TopicEntry] = {}
    custom: Dict[str, str] = {}
    for path in paths:
        view = _FileView(path)
        tc = {}
        for cid, (topic, type_name, qos, type_hash) in view.channels.items():
            n = view.counts.get(cid, 0)
            tc[topic] = tc.get(topic, 0) + n
            t = topics.setdefault(topic, TopicEntry(topic, type_name, qos, type_hash, 0))
            t.message_count += n
        entries.append(FileEntry(view.path, view.message_count, view.start_ns, view.end_ns, tc))
        custom.update(view.metadata.get(BagWriter.RUN_METADATA_NAME, {}))
    return entries, list(topics.values()), custom


def reindex(directory: str) -> str:
    """Rewrite ``directory/metadata.yaml`` from the MCAP files alone; returns its path.

    Whatever the old ``metadata.yaml`` holds (missing, stale, corrupt) is ignored.
    """
    entries, topics, custom = scan_directory(directory)
    return write_metadata_yaml(directory, bag_metadata(entries, topics, custom))
