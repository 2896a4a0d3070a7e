"""One MCAP file through the ``mcap`` library: written crash-safe, scanned when cut short.

Writing is :class:`mcap.writer.Writer` (chunked, zstd, lz4 or none, message indexes, summary
at close, the ``ros2`` profile). Crash safety: the project closes each chunk itself, by size
(``chunk_size``, uncompressed) and by age (``chunk_max_age_s``), with ``Writer.flush()``,
which finishes the chunk and writes it to the file; the file is then flushed to the OS (and
optionally fsynced), so a process killed with SIGKILL leaves every closed chunk readable.
The library's own size trigger is switched off (it would close a chunk without flushing the
file). Reading a finished file goes through the library's indexed reader
(:mod:`uav_bag.reader`); a file cut short is read record by record with the library's
:class:`mcap.stream_reader.StreamReader` up to its last complete record (:func:`scan`).

Pure Python; never imports rclpy.
"""
from dataclasses import dataclass, field
import io
import os
import time
from typing import BinaryIO, Dict, Iterator, List, Optional, Tuple

from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader
from mcap.writer import CompressionType, Writer

from uav_bag.errors import BagNotFoundError, BagWriteError, CorruptBagError

MAGIC = b'\x89MCAP0\r\n'
COMPRESSIONS = ('zstd', 'lz4', 'none')
_LIBRARY_TYPES = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                  'none': CompressionType.NONE}
_MESSAGE_OVERHEAD = 31        # record header + channel, sequence, times [bytes]
_NEVER = 1 << 62              # the library's chunk size: never closes a chunk on its own


class McapFileWriter:
    """Writes one MCAP file with the ``ros2`` profile (see the module doc).

    ``chunk_size`` [bytes, uncompressed] and ``chunk_max_age_s`` [s, wall clock] bound how much
    a SIGKILL can lose: the open chunk is closed (compressed, written, flushed) when it reaches
    either. ``fsync`` additionally forces each chunk to the disk (power-loss safety, slower).
    """

    def __init__(self, path: str, compression: str = 'zstd', chunk_size: int = 1 << 20,
                 chunk_max_age_s: float = 1.0, profile: str = 'ros2',
                 library: str = 'uav_bag', fsync: bool = False):
        if compression not in COMPRESSIONS:
            raise ValueError(
                f'unknown chunk compression {compression!r}; expected one of {COMPRESSIONS}')
        if chunk_size <= 0:
            raise ValueError(f'chunk_size must be > 0 bytes, got {chunk_size}')
        if chunk_max_age_s <= 0:
            raise ValueError(f'chunk_max_age_s must be > 0 s, got {chunk_max_age_s}')
        self.path = path
        self._chunk_size = int(chunk_size)
        self._max_age = float(chunk_max_age_s)
        self._fsync = fsync
        try:
            self._f: Optional[BinaryIO] = open(path, 'xb')
        except FileExistsError:
            raise BagWriteError(f'refusing to overwrite existing bag file {path}') from None
        except OSError as exc:
            raise BagWriteError(f'cannot create bag file {path}: {exc.strerror}') from None
        self._w = Writer(self._f, chunk_size=_NEVER, compression=_LIBRARY_TYPES[compression])
        self._w.start(profile=profile, library=library)
        self._f.flush()
        self._schemas = 0
        self._channel_counts: Dict[int, int] = {}
        self._open_bytes = 0            # uncompressed bytes in the open chunk
        self._open_messages = 0
        self._chunk_opened = 0.0
        self.message_count = 0
        self.message_start_time = 0
        self.message_end_time = 0

    # -- definitions -------------------------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Register a schema; returns its id (stored with the next chunk that is written)."""
        self._check_open()
        self._schemas += 1
        return self._w.register_schema(name, encoding, data)

    def add_channel(self, topic: str, schema_id: int, message_encoding: str = 'cdr',
                    metadata: Optional[Dict[str, str]] = None) -> int:
        """Register a channel; returns its id."""
        self._check_open()
        if not 0 < schema_id <= self._schemas:
            raise BagWriteError(f'{self.path}: channel {topic!r} names unknown schema {schema_id}')
        cid = self._w.register_channel(topic, message_encoding, schema_id, dict(metadata or {}))
        self._channel_counts[cid] = 0
        return cid

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Write a Metadata record (string map) to the data section (after the open chunk)."""
        self._check_open()
        self.flush_chunk()
        self._w.add_metadata(name, dict(data))
        self._sync()

    # -- messages ----------------------------------------------------------------------------
    def write(self, channel_id: int, log_time: int, publish_time: int, data: bytes,
              sequence: int = 0) -> None:
        """Append one serialized message to the open chunk (times in ns)."""
        if self._f is None:
            raise BagWriteError(f'{self.path}: write after close')
        counts = self._channel_counts
        if channel_id not in counts:
            raise BagWriteError(f'{self.path}: unknown channel id {channel_id}')
        if not self._open_messages:
            self._chunk_opened = time.monotonic()
        self._w.add_message(channel_id, log_time, data, publish_time, sequence & 0xFFFFFFFF)
        counts[channel_id] += 1
        if self.message_count == 0:
            self.message_start_time = self.message_end_time = log_time
        elif log_time < self.message_start_time:
            self.message_start_time = log_time
        elif log_time > self.message_end_time:
            self.message_end_time = log_time
        self.message_count += 1
        self._open_messages += 1
        self._open_bytes += _MESSAGE_OVERHEAD + len(data)
        if self._open_bytes >= self._chunk_size:
            self.flush_chunk()

    def flush_if_due(self, now: Optional[float] = None) -> bool:
        """Close the open chunk if it is older than ``chunk_max_age_s``; returns True if so."""
        if self._open_messages and ((time.monotonic() if now is None else now)
                                    - self._chunk_opened >= self._max_age):
            self.flush_chunk()
            return True
        return False

    def flush_chunk(self) -> None:
        """Close the open chunk with ``Writer.flush`` (compressed, indexed, written); sync."""
        if self._f is None or not self._open_messages:
            return
        self._w.flush()
        self._sync()
        self._open_bytes = 0
        self._open_messages = 0

    # -- state -------------------------------------------------------------------------------
    @property
    def size(self) -> int:
        """Bytes written to the file so far plus the open chunk (uncompressed) [bytes]."""
        return (self._f.tell() if self._f is not None else 0) + self._open_bytes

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
        self._w.finish()
        self._sync()
        self._f.close()
        self._f = None

    def _sync(self) -> None:
        self._f.flush()
        if self._fsync:
            os.fsync(self._f.fileno())

    def _check_open(self) -> None:
        if self._f is None:
            raise BagWriteError(f'{self.path}: bag file already closed')


# -- reading files cut short -----------------------------------------------------------------
@dataclass
class ScanResult:
    """What :func:`scan` found in a file, up to the last complete record."""

    path: str
    profile: str = ''
    library: str = ''
    #: schema id -> :class:`mcap.records.Schema` (id, name, encoding, data)
    schemas: Dict[int, Schema] = field(default_factory=dict)
    #: channel id -> :class:`mcap.records.Channel` (id, schema_id, topic, message_encoding,
    #: metadata)
    channels: Dict[int, Channel] = field(default_factory=dict)
    metadata: List[Tuple[str, Dict[str, str]]] = field(default_factory=list)
    chunks: int = 0
    compression: str = ''
    complete: bool = False
    #: bytes after the last complete record (a partial chunk cut by a crash) [bytes]
    trailing_bytes: int = 0
    #: why the scan stopped early, '' if the footer was reached
    problem: str = ''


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


def scan(path: str, result: Optional[ScanResult] = None) -> Iterator[Message]:
    """Yield every message of ``path`` in file order, up to its last complete record.

    The records come from the library's :class:`~mcap.stream_reader.StreamReader` (chunks
    decompressed); yields :class:`mcap.records.Message` (channel_id, sequence, log_time,
    publish_time, data). Fills ``result`` (schemas, channels, metadata, whether the footer
    was reached, the bytes after the last complete record). A file that does not start with
    the MCAP magic raises :class:`CorruptBagError` naming it; a file cut short does not raise.
    """
    res = result if result is not None else ScanResult(path)
    res.path = path
    with open_for_read(path) as f:
        size = os.fstat(f.fileno()).st_size
        magic = f.read(len(MAGIC))
        if magic != MAGIC:
            raise CorruptBagError(f'{path} is not an MCAP file (bad magic {magic[:8]!r})')
        f.seek(0)
        good = len(MAGIC)               # end of the last complete record [bytes]
        records = StreamReader(f, emit_chunks=True).records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                res.problem = res.problem or f'file ends at byte {good} without a footer'
                break
            except (EndOfFile, InvalidMagic) as exc:
                res.problem = f'record cut at byte {good} ({type(exc).__name__})'
                break
            except (McapError, ValueError, EOFError, OSError) as exc:
                res.problem = f'record at byte {good} is corrupt ({exc})'
                break
            except Exception as exc:   # zstandard / lz4 errors: a damaged chunk
                res.problem = f'chunk at byte {good} does not decompress ({exc})'
                break
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=False)
                except Exception as exc:   # noqa: BLE001 - damaged compressed data
                    res.problem = f'chunk at byte {good} does not decompress ({exc})'
                    break
                res.chunks += 1
                res.compression = rec.compression or 'none'
                good = f.tell()
                for item in inner:
                    if isinstance(item, Message):
                        yield item
                    else:
                        _note(res, item)
                continue
            good = f.tell()
            if isinstance(rec, Message):
                yield rec
            elif isinstance(rec, (DataEnd, Footer)):
                # the summary repeats what the data section held; the scan can stop here
                res.complete = True
                res.problem = ''
                break
            else:
                _note(res, rec)
        res.trailing_bytes = 0 if res.complete else max(0, size - good)


def _note(res: ScanResult, rec) -> None:
    if isinstance(rec, Schema):
        res.schemas.setdefault(rec.id, rec)
    elif isinstance(rec, Channel):
        res.channels.setdefault(rec.id, rec)
    elif isinstance(rec, Header):
        res.profile, res.library = rec.profile, rec.library
    elif isinstance(rec, Metadata):
        res.metadata.append((rec.name, dict(rec.metadata)))


def has_footer(path: str) -> bool:
    """Tell whether ``path`` ends with a Footer record and the magic (a finished file)."""
    with open_for_read(path) as f:
        f.seek(0, io.SEEK_END)
        size = f.tell()
        footer = 1 + 8 + 20          # opcode, length, summary start, summary offset, crc
        if size < 2 * len(MAGIC) + footer:
            return False
        f.seek(size - len(MAGIC) - footer)
        tail = f.read()
    return (tail[-len(MAGIC):] == MAGIC and tail[0] == 0x02
            and int.from_bytes(tail[1:9], 'little') == 20)
