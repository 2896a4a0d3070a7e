"""One MCAP file, written crash-safe, and a tolerant scanner for files cut short.

The writer emits the record layout of the MCAP specification (v0) as ``rosbag2_storage_mcap``
does with its defaults: chunked data section (zstd, lz4 or none), a Message Index after every
chunk, no chunk CRCs, and a summary (schemas, channels, statistics, chunk and metadata indexes,
summary offsets) at close. Departure from the mcap library's writer (why it is not used): schema
and channel records go to the data section *before* the chunk that first uses them and every
closed chunk is flushed to the OS at once, so a process killed with SIGKILL leaves a file whose
every complete chunk is readable; chunks are also closed by age, not only by size.

Pure Python (struct, zstandard / lz4); never imports rclpy.
"""
from dataclasses import dataclass, field
import io
import os
import struct
import time
from typing import BinaryIO, Dict, Iterator, List, Optional, Tuple, Union

from uav_common.bag.errors import BagNotFoundError, BagWriteError, CorruptBagError

MAGIC = b'\x89MCAP0\r\n'

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

COMPRESSIONS = ('zstd', 'lz4', 'none')

_REC = struct.Struct('<BQ')
_MSG = struct.Struct('<BQHIQQ')          # record prefix + channel, sequence, log, publish
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')


def _str(value: str) -> bytes:
    raw = value.encode('utf-8')
    return _U32.pack(len(raw)) + raw


def _bytes32(value: bytes) -> bytes:
    return _U32.pack(len(value)) + value


def _map_str(mapping: Dict[str, str]) -> bytes:
    body = b''.join(_str(k) + _str(v) for k, v in sorted(mapping.items()))
    return _U32.pack(len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return _REC.pack(opcode, len(body)) + body


@dataclass(frozen=True)
class SchemaRecord:
    """A Schema record: ``id`` (>= 1), ``name`` (``pkg/msg/Type``), ``encoding``, ``data``."""

    id: int
    name: str
    encoding: str
    data: bytes

    def encode(self) -> bytes:
        """Return the full record bytes (opcode, length, body)."""
        return _record(OP_SCHEMA, _U16.pack(self.id) + _str(self.name) + _str(self.encoding)
                       + _bytes32(self.data))


@dataclass(frozen=True)
class ChannelRecord:
    """A Channel record: ``id``, ``schema_id``, ``topic``, ``message_encoding``, ``metadata``."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: Dict[str, str] = field(default_factory=dict)

    def encode(self) -> bytes:
        """Return the full record bytes (opcode, length, body)."""
        return _record(OP_CHANNEL, _U16.pack(self.id) + _U16.pack(self.schema_id)
                       + _str(self.topic) + _str(self.message_encoding)
                       + _map_str(self.metadata))


def metadata_record(name: str, data: Dict[str, str]) -> bytes:
    """Return a Metadata record (name, string map)."""
    return _record(OP_METADATA, _str(name) + _map_str(data))


class _Compressor:
    def __init__(self, compression: str, level: int):
        if compression not in COMPRESSIONS:
            raise ValueError(
                f'unknown chunk compression {compression!r}; expected one of {COMPRESSIONS}')
        self.name = '' if compression == 'none' else compression
        self._fn = None
        if compression == 'zstd':
            import zstandard
            self._fn = zstandard.ZstdCompressor(level=level).compress
        elif compression == 'lz4':
            import lz4.frame
            self._fn = lz4.frame.compress

    def __call__(self, data: bytes) -> bytes:
        return data if self._fn is None else self._fn(data)


class McapFileWriter:
    """Writes one MCAP file with the ``ros2`` profile.

    ``chunk_size`` [bytes, uncompressed] and ``chunk_max_age_s`` [s, wall clock] bound how much
    a SIGKILL can lose: the open chunk is closed (compressed, written, flushed) when it reaches
    either. ``fsync`` additionally forces each chunk to the disk (power-loss safety, slower).
    """

    def __init__(self, path: str, compression: str = 'zstd', chunk_size: int = 1 << 20,
                 chunk_max_age_s: float = 1.0, compression_level: int = 3,
                 profile: str = 'ros2', library: str = 'uav_common.bag', fsync: bool = False):
        if chunk_size <= 0:
            raise ValueError(f'chunk_size must be > 0 bytes, got {chunk_size}')
        if chunk_max_age_s <= 0:
            raise ValueError(f'chunk_max_age_s must be > 0 s, got {chunk_max_age_s}')
        self.path = path
        self._compress = _Compressor(compression, compression_level)
        self._chunk_size = int(chunk_size)
        self._max_age = float(chunk_max_age_s)
        self._fsync = fsync
        try:
            self._f: Optional[BinaryIO] = open(path, 'xb')
        except FileExistsError:
            raise BagWriteError(f'refusing to overwrite existing bag file {path}') from None
        except OSError as exc:
            raise BagWriteError(f'cannot create bag file {path}: {exc.strerror}') from None
        self._f.write(MAGIC + _record(OP_HEADER, _str(profile) + _str(library)))
        self._offset = self._f.tell()
        self._schemas: List[SchemaRecord] = []
        self._channels: Dict[int, ChannelRecord] = {}
        self._chunk = bytearray()
        self._chunk_index: Dict[int, List[Tuple[int, int]]] = {}
        self._chunk_start = 0
        self._chunk_end = 0
        self._chunk_opened = 0.0
        self._chunk_indexes: List[bytes] = []
        self._metadata_indexes: List[bytes] = []
        self._channel_counts: Dict[int, int] = {}
        self.message_count = 0
        self.message_start_time = 0
        self.message_end_time = 0
        self._f.flush()

    # -- definitions -------------------------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Register a schema; returns its id. Written to the file at once."""
        self._check_open()
        rec = SchemaRecord(len(self._schemas) + 1, name, encoding, data)
        self._schemas.append(rec)
        self._write_direct(rec.encode())
        return rec.id

    def add_channel(self, topic: str, schema_id: int, message_encoding: str = 'cdr',
                    metadata: Optional[Dict[str, str]] = None) -> int:
        """Register a channel; returns its id. Written to the file at once."""
        self._check_open()
        if not 0 < schema_id <= len(self._schemas):
            raise BagWriteError(f'{self.path}: channel {topic!r} names unknown schema {schema_id}')
        rec = ChannelRecord(len(self._channels) + 1, schema_id, topic, message_encoding,
                            dict(metadata or {}))
        self._channels[rec.id] = rec
        self._channel_counts[rec.id] = 0
        self._write_direct(rec.encode())
        return rec.id

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Write a Metadata record (string map) to the data section at once."""
        self._check_open()
        rec = metadata_record(name, data)
        offset = self._write_direct(rec)
        self._metadata_indexes.append(_record(OP_METADATA_INDEX, _U64.pack(offset)
                                              + _U64.pack(len(rec)) + _str(name)))

    # -- messages ----------------------------------------------------------------------------
    def write(self, channel_id: int, log_time: int, publish_time: int, data: bytes,
              sequence: int = 0) -> None:
        """Append one serialized message to the open chunk (times in ns)."""
        if self._f is None:
            raise BagWriteError(f'{self.path}: write after close')
        counts = self._channel_counts
        if channel_id not in counts:
            raise BagWriteError(f'{self.path}: unknown channel id {channel_id}')
        chunk = self._chunk
        if not chunk:
            self._chunk_start = log_time
            self._chunk_end = log_time
            self._chunk_opened = time.monotonic()
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        index = self._chunk_index.get(channel_id)
        if index is None:
            index = self._chunk_index[channel_id] = []
        index.append((log_time, len(chunk)))
        chunk += _MSG.pack(OP_MESSAGE, 22 + len(data), channel_id, sequence & 0xFFFFFFFF,
                           log_time, publish_time)
        chunk += data
        counts[channel_id] += 1
        if self.message_count == 0:
            self.message_start_time = log_time
            self.message_end_time = log_time
        elif log_time < self.message_start_time:
            self.message_start_time = log_time
        elif log_time > self.message_end_time:
            self.message_end_time = log_time
        self.message_count += 1
        if len(chunk) >= self._chunk_size:
            self.flush_chunk()

    def flush_if_due(self, now: Optional[float] = None) -> bool:
        """Close the open chunk if it is older than ``chunk_max_age_s``; returns True if so."""
        if self._chunk and ((time.monotonic() if now is None else now) - self._chunk_opened
                            >= self._max_age):
            self.flush_chunk()
            return True
        return False

    def flush_chunk(self) -> None:
        """Compress and write the open chunk and its message indexes; flush the file."""
        if self._f is None or not self._chunk:
            return
        raw = bytes(self._chunk)
        data = self._compress(raw)
        body = (_U64.pack(self._chunk_start) + _U64.pack(self._chunk_end)
                + _U64.pack(len(raw)) + _U32.pack(0) + _str(self._compress.name)
                + _U64.pack(len(data)))
        chunk_offset = self._offset
        head = _REC.pack(OP_CHUNK, len(body) + len(data)) + body
        out = [head, data]
        chunk_len = len(head) + len(data)
        pos = chunk_offset + chunk_len
        index_offsets = []
        for cid in sorted(self._chunk_index):
            entries = sorted(self._chunk_index[cid])
            rec = _record(OP_MESSAGE_INDEX, _U16.pack(cid) + _U32.pack(16 * len(entries))
                          + b''.join(_U64.pack(t) + _U64.pack(o) for t, o in entries))
            index_offsets.append((cid, pos))
            pos += len(rec)
            out.append(rec)
        index_len = pos - chunk_offset - chunk_len
        self._f.write(b''.join(out))
        self._offset = pos
        self._f.flush()
        if self._fsync:
            os.fsync(self._f.fileno())
        offsets_body = b''.join(_U16.pack(c) + _U64.pack(o) for c, o in index_offsets)
        self._chunk_indexes.append(_record(
            OP_CHUNK_INDEX, _U64.pack(self._chunk_start) + _U64.pack(self._chunk_end)
            + _U64.pack(chunk_offset) + _U64.pack(chunk_len) + _bytes32(offsets_body)
            + _U64.pack(index_len) + _str(self._compress.name) + _U64.pack(len(data))
            + _U64.pack(len(raw))))
        self._chunk = bytearray()
        self._chunk_index = {}

    # -- state -------------------------------------------------------------------------------
    @property
    def size(self) -> int:
        """Bytes written to the file so far plus the open chunk (uncompressed) [bytes]."""
        return self._offset + len(self._chunk)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran."""
        return self._f is None

    def channel_counts(self) -> Dict[int, int]:
        """Messages written per channel id."""
        return dict(self._channel_counts)

    def close(self, final_metadata: Optional[Dict[str, Dict[str, str]]] = None) -> None:
        """Flush the open chunk, write ``final_metadata`` records, the summary and the footer."""
        if self._f is None:
            return
        self.flush_chunk()
        for name, data in (final_metadata or {}).items():
            self.add_metadata(name, data)
        out = [_record(OP_DATA_END, _U32.pack(0))]
        pos = self._offset + len(out[0])
        summary_start = pos
        groups = []

        def group(opcode: int, records: List[bytes]) -> None:
            nonlocal pos
            if not records:
                return
            start = pos
            for rec in records:
                out.append(rec)
                pos += len(rec)
            groups.append((opcode, start, pos - start))

        group(OP_SCHEMA, [s.encode() for s in self._schemas])
        group(OP_CHANNEL, [c.encode() for c in self._channels.values()])
        counts = b''.join(_U16.pack(c) + _U64.pack(n)
                          for c, n in sorted(self._channel_counts.items()))
        group(OP_STATISTICS, [_record(
            OP_STATISTICS, _U64.pack(self.message_count) + _U16.pack(len(self._schemas))
            + _U32.pack(len(self._channels)) + _U32.pack(0)
            + _U32.pack(len(self._metadata_indexes)) + _U32.pack(len(self._chunk_indexes))
            + _U64.pack(self.message_start_time) + _U64.pack(self.message_end_time)
            + _bytes32(counts))])
        group(OP_CHUNK_INDEX, self._chunk_indexes)
        group(OP_METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = pos
        for opcode, start, length in groups:
            rec = _record(OP_SUMMARY_OFFSET, bytes((opcode,)) + _U64.pack(start)
                          + _U64.pack(length))
            out.append(rec)
            pos += len(rec)
        out.append(_record(OP_FOOTER, _U64.pack(summary_start) + _U64.pack(summary_offset_start)
                           + _U32.pack(0)))
        out.append(MAGIC)
        self._f.write(b''.join(out))
        self._f.flush()
        if self._fsync:
            os.fsync(self._f.fileno())
        self._f.close()
        self._f = None

    def _write_direct(self, rec: bytes) -> int:
        # Records outside chunks go after the chunk that is open: close it first so that the
        # file stays in the order records were produced.
        self.flush_chunk()
        offset = self._offset
        self._f.write(rec)
        self._offset += len(rec)
        self._f.flush()
        return offset

    def _check_open(self) -> None:
        if self._f is None:
            raise BagWriteError(f'{self.path}: bag file already closed')


# -- tolerant scanning -----------------------------------------------------------------------
@dataclass(frozen=True)
class ScannedMessage:
    """A message found by :func:`scan`: channel id, sequence, times [ns], payload."""

    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class ScanResult:
    """What :func:`scan` found in a file, up to the last complete record."""

    path: str
    profile: str = ''
    library: str = ''
    schemas: Dict[int, SchemaRecord] = field(default_factory=dict)
    channels: Dict[int, ChannelRecord] = field(default_factory=dict)
    metadata: List[Tuple[str, Dict[str, str]]] = field(default_factory=list)
    chunks: int = 0
    compression: str = ''
    complete: bool = False
    #: bytes after the last complete record (a partial chunk cut by a crash) [bytes]
    trailing_bytes: int = 0
    #: why the scan stopped early, '' if the footer was reached
    problem: str = ''


class _Cursor:
    def __init__(self, buf: Union[bytes, memoryview], pos: int = 0):
        self.buf = buf
        self.pos = pos

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.buf):
            raise struct.error(f'need {n} bytes at {self.pos}, record has {len(self.buf)}')
        out = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return out

    def u16(self) -> int:
        return _U16.unpack(self.take(2))[0]

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def u64(self) -> int:
        return _U64.unpack(self.take(8))[0]

    def string(self) -> str:
        return self.take(self.u32()).decode('utf-8')

    def str_map(self) -> Dict[str, str]:
        end = self.pos + self.u32()
        out = {}
        while self.pos < end:
            key = self.string()
            out[key] = self.string()
        return out


def _parse_schema(body: bytes) -> SchemaRecord:
    c = _Cursor(body)
    sid = c.u16()
    name = c.string()
    enc = c.string()
    return SchemaRecord(sid, name, enc, c.take(c.u32()))


def _parse_channel(body: bytes) -> ChannelRecord:
    c = _Cursor(body)
    cid = c.u16()
    sid = c.u16()
    topic = c.string()
    enc = c.string()
    return ChannelRecord(cid, sid, topic, enc, c.str_map())


def _parse_message(body: Union[bytes, memoryview]) -> ScannedMessage:
    cid, seq, log, pub = struct.unpack_from('<HIQQ', body, 0)
    return ScannedMessage(cid, seq, log, pub, bytes(body[22:]))


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise CorruptBagError(f'unsupported chunk compression {compression!r}')


def open_for_read(path: str) -> BinaryIO:
    """Open ``path`` for reading; a missing file raises :class:`BagNotFoundError` naming it."""
    if not os.path.exists(path):
        raise BagNotFoundError(f'bag file {path} does not exist')
    if os.path.isdir(path):
        raise CorruptBagError(f'{path} is a directory, expected an .mcap file')
    try:
        return open(path, 'rb')
    except OSError as exc:
        raise BagNotFoundError(f'cannot open bag file {path}: {exc.strerror}') from None


def scan(path: str, result: Optional[ScanResult] = None) -> Iterator[ScannedMessage]:
    """Yield every message of ``path`` in file order, up to its last complete record.

    Fills ``result`` (schemas, channels, metadata, whether the footer was reached, the
    trailing bytes of a cut chunk). A file that does not start with the MCAP magic raises
    :class:`CorruptBagError` naming it; a file cut short does not raise.
    """
    res = result if result is not None else ScanResult(path)
    res.path = path
    with open_for_read(path) as f:
        size = os.fstat(f.fileno()).st_size
        magic = f.read(len(MAGIC))
        if magic != MAGIC:
            raise CorruptBagError(f'{path} is not an MCAP file (bad magic {magic[:8]!r})')
        pos = len(MAGIC)
        while True:
            head = f.read(_REC.size)
            if len(head) < _REC.size:
                res.trailing_bytes = len(head)
                res.problem = '' if not head else f'record header cut at byte {pos}'
                if not head:
                    res.problem = f'file ends at byte {pos} without a footer'
                return
            opcode, length = _REC.unpack(head)
            if length > size - pos - _REC.size:
                res.trailing_bytes = size - pos
                res.problem = (f'record 0x{opcode:02x} at byte {pos} claims {length} bytes, '
                               f'file has {size - pos - _REC.size} left')
                return
            body = f.read(length)
            try:
                if opcode == OP_CHUNK:
                    c = _Cursor(body)
                    c.u64()
                    c.u64()
                    usize = c.u64()
                    c.u32()
                    comp = c.string()
                    clen = c.u64()
                    raw = _decompress(comp, body[c.pos:c.pos + clen], usize)
                    res.chunks += 1
                    res.compression = comp or 'none'
                    inner = memoryview(raw)
                    ipos = 0
                    while ipos + _REC.size <= len(raw):
                        iop, ilen = _REC.unpack_from(raw, ipos)
                        ibody = inner[ipos + _REC.size:ipos + _REC.size + ilen]
                        ipos += _REC.size + ilen
                        if iop == OP_MESSAGE:
                            yield _parse_message(ibody)
                        elif iop == OP_SCHEMA:
                            rec = _parse_schema(bytes(ibody))
                            res.schemas[rec.id] = rec
                        elif iop == OP_CHANNEL:
                            rec = _parse_channel(bytes(ibody))
                            res.channels[rec.id] = rec
                elif opcode == OP_MESSAGE:
                    yield _parse_message(body)
                elif opcode == OP_SCHEMA:
                    rec = _parse_schema(body)
                    res.schemas.setdefault(rec.id, rec)
                elif opcode == OP_CHANNEL:
                    rec = _parse_channel(body)
                    res.channels.setdefault(rec.id, rec)
                elif opcode == OP_HEADER:
                    c = _Cursor(body)
                    res.profile = c.string()
                    res.library = c.string()
                elif opcode == OP_METADATA:
                    c = _Cursor(body)
                    name = c.string()
                    res.metadata.append((name, c.str_map()))
                elif opcode == OP_DATA_END:
                    # the summary repeats what the data section held; the scan can stop here
                    res.complete = True
                    return
                elif opcode == OP_FOOTER:
                    res.complete = True
                    return
            except (struct.error, UnicodeDecodeError, ValueError, RuntimeError) as exc:
                if isinstance(exc, CorruptBagError):
                    raise
                res.trailing_bytes = size - pos
                res.problem = f'record 0x{opcode:02x} at byte {pos} is corrupt ({exc})'
                return
            except Exception as exc:  # zstandard.ZstdError, lz4 errors: a damaged chunk
                res.trailing_bytes = size - pos
                res.problem = f'chunk at byte {pos} does not decompress ({exc})'
                return
            pos += _REC.size + length


def has_footer(path: str) -> bool:
    """Tell whether ``path`` ends with a Footer record and the magic (a finished file)."""
    with open_for_read(path) as f:
        f.seek(0, io.SEEK_END)
        size = f.tell()
        if size < 2 * len(MAGIC) + _REC.size + 20:
            return False
        f.seek(size - len(MAGIC) - _REC.size - 20)
        tail = f.read()
    return (tail[-len(MAGIC):] == MAGIC and tail[0] == OP_FOOTER
            and _U64.unpack_from(tail, 1)[0] == 20)
