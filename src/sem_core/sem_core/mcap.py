"""MCAP storage that survives a crash, and a reader for MCAP files that did not end.

``McapStorage`` is the storage a ``rosbags.rosbag2.Writer`` writes through (see
``sem_core.bag.BagWriter``). It differs from rosbags' own MCAP writer in what a killed recorder
leaves behind:

- schema and channel records go to the file at once, outside any chunk, so a file cut anywhere
  after them still says what its messages are;
- a chunk is closed when it holds ``chunk_bytes`` or when its first message is
  ``chunk_seconds`` old (``close_older_than``, called by the recorder's timer), and the file is
  flushed to the operating system after every chunk: a SIGKILL loses at most the open chunk;
- every chunk carries the CRC-32 of its records, so a changed byte is found on reading.

``McapScan`` reads an MCAP file record by record from its start, without its summary or footer:
it keeps every chunk whose records are whole and whose CRC matches, reports what it could not
read (a cut end, a chunk with a wrong CRC, bytes that are no record) and resynchronises on the
next chunk after damage. The format is the MCAP specification (mcap.dev/spec), ros2 profile.
"""

from __future__ import annotations

import heapq
import mmap
import struct
import time
import zlib
from collections import defaultdict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ['McapScan', 'McapStorage', 'ScanChannel', 'ScanChunk']

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX = 0x06, 0x07, 0x08
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = (
    0x0B, 0x0C, 0x0D, 0x0E, 0x0F)

CHUNK_BYTES = 1 << 20     # a chunk is closed when its records reach this size ...
CHUNK_SECONDS = 0.25      # ... or when its first message is this old (wall time)


def _u16(v: int) -> bytes:
    return struct.pack('<H', v)


def _u32(v: int) -> bytes:
    return struct.pack('<I', v)


def _u64(v: int) -> bytes:
    return struct.pack('<Q', v)


def _str(s: str) -> bytes:
    raw = s.encode()
    return _u32(len(raw)) + raw


def _record(op: int, body: bytes) -> bytes:
    return bytes([op]) + _u64(len(body)) + body


def _string_map(pairs: Iterable[tuple[str, str]]) -> bytes:
    body = b''.join(_str(k) + _str(v) for k, v in pairs)
    return _u32(len(body)) + body


@dataclass
class _ChunkIndex:
    start_ns: int
    end_ns: int
    offset: int
    length: int
    index_offsets: dict[int, int]
    index_length: int
    size: int


class McapStorage:
    """The rosbags ``StorageWriter`` protocol, writing a crash-safe MCAP file (see module doc)."""

    def __init__(self, path: Path, compression, *, chunk_bytes: int = CHUNK_BYTES) -> None:
        if getattr(compression, 'name', 'NONE') != 'NONE':
            raise ValueError('McapStorage writes uncompressed chunks only')
        self.path = Path(path) / f'{Path(path).name}.mcap'
        self.chunk_bytes = int(chunk_bytes)
        self._file = self.path.open('xb')
        self._schemas: dict[str, int] = {}
        self._schema_records: list[bytes] = []
        self._channel_records: list[bytes] = []
        self._chunks: list[_ChunkIndex] = []
        self._counts: dict[int, int] = {}
        self._start_ns = 2**63 - 1
        self._end_ns = 0
        self._new_chunk()
        self._emit(MAGIC + _record(OP_HEADER, _str('ros2') + _str('sem_core.mcap')))

    def _emit(self, data: bytes) -> None:
        self._file.write(data)
        self._file.flush()

    def _new_chunk(self) -> None:
        self._buf = bytearray()
        self._index: dict[int, list[tuple[int, int]]] = defaultdict(list)
        self._chunk_start_ns = 2**63 - 1
        self._chunk_end_ns = 0
        self._opened_at = 0.0

    # --- the StorageWriter protocol -----------------------------------------------------------
    def add_msgtype(self, connection) -> None:
        if connection.msgtype in self._schemas:
            return
        sid = len(self._schemas) + 1
        self._schemas[connection.msgtype] = sid
        encoding = 'ros2msg' if connection.msgdef.format.name == 'MSG' else 'ros2idl'
        data = connection.msgdef.data.encode()
        rec = _record(OP_SCHEMA, _u16(sid) + _str(connection.msgtype) + _str(encoding)
                      + _u32(len(data)) + data)
        self._schema_records.append(rec)
        self._emit(rec)

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        sid = self._schemas[connection.msgtype]
        meta = _string_map([('offered_qos_profiles', offered_qos_profiles),
                            ('type_description_hash', connection.digest or '')])
        rec = _record(OP_CHANNEL, _u16(connection.id) + _u16(sid) + _str(connection.topic)
                      + _str(connection.ext.serialization_format) + meta)
        self._channel_records.append(rec)
        self._counts[connection.id] = 0
        self._emit(rec)

    def write(self, connection, timestamp: int, data: bytes | memoryview) -> None:
        if not self._buf:
            self._opened_at = time.monotonic()
        cid = connection.id
        self._index[cid].append((timestamp, len(self._buf)))
        self._buf += _record(OP_MESSAGE, _u16(cid) + _u32(0) + _u64(timestamp) + _u64(timestamp)
                             + bytes(data))
        self._chunk_start_ns = min(self._chunk_start_ns, timestamp)
        self._chunk_end_ns = max(self._chunk_end_ns, timestamp)
        self._start_ns = min(self._start_ns, timestamp)
        self._end_ns = max(self._end_ns, timestamp)
        self._counts[cid] += 1
        if len(self._buf) >= self.chunk_bytes:
            self.close_chunk()

    def close(self, version: int, metadata: str) -> None:
        del version
        self.close_chunk()
        out = bytearray()
        data_at = self._file.tell()
        meta = _record(OP_METADATA, _str('rosbag2') + _string_map([('serialized_metadata',
                                                                     metadata)]))
        out += meta
        out += _record(OP_DATA_END, _u32(0))
        summary_start = data_at + len(out)
        groups = []

        def group(op: int, records: list[bytes]) -> None:
            if records:
                groups.append((op, data_at + len(out), sum(map(len, records))))
                for r in records:
                    out.extend(r)

        group(OP_SCHEMA, self._schema_records)
        group(OP_CHANNEL, self._channel_records)
        group(OP_CHUNK_INDEX, [self._chunk_index_record(c) for c in self._chunks])
        group(OP_METADATA_INDEX, [_record(OP_METADATA_INDEX, _u64(data_at) + _u64(len(meta))
                                          + _str('rosbag2'))])
        counts = b''.join(_u16(c) + _u64(n) for c, n in sorted(self._counts.items()))
        stats = (_u64(sum(self._counts.values())) + _u16(len(self._schemas))
                 + _u32(len(self._counts)) + _u32(0) + _u32(1) + _u32(len(self._chunks))
                 + _u64(self._start_ns) + _u64(self._end_ns) + _u32(len(counts)) + counts)
        group(OP_STATISTICS, [_record(OP_STATISTICS, stats)])
        offsets_at = data_at + len(out)
        for op, start, length in groups:
            out += _record(OP_SUMMARY_OFFSET, bytes([op]) + _u64(start) + _u64(length))
        out += _record(OP_FOOTER, _u64(summary_start) + _u64(offsets_at) + _u32(0)) + MAGIC
        self._emit(bytes(out))
        self._file.close()

    def abort(self) -> None:
        self.close_chunk()
        self._file.close()

    # --- chunks -------------------------------------------------------------------------------
    def close_older_than(self, seconds: float = CHUNK_SECONDS) -> None:
        """Close the open chunk when its first message is ``seconds`` old (the time bound)."""
        if self._buf and time.monotonic() - self._opened_at >= seconds:
            self.close_chunk()

    def close_chunk(self) -> None:
        if not self._buf:
            return
        records = bytes(self._buf)
        body = (_u64(self._chunk_start_ns) + _u64(self._chunk_end_ns) + _u64(len(records))
                + _u32(zlib.crc32(records)) + _str('') + _u64(len(records)) + records)
        chunk = _record(OP_CHUNK, body)
        offset = self._file.tell()
        out = bytearray(chunk)
        index_offsets = {}
        for cid in sorted(self._index):
            index_offsets[cid] = offset + len(out)
            entries = b''.join(_u64(t) + _u64(o) for t, o in self._index[cid])
            out += _record(OP_MESSAGE_INDEX, _u16(cid) + _u32(len(entries)) + entries)
        self._chunks.append(_ChunkIndex(self._chunk_start_ns, self._chunk_end_ns, offset,
                                        len(chunk), index_offsets, len(out) - len(chunk),
                                        len(records)))
        self._emit(bytes(out))
        self._new_chunk()

    @staticmethod
    def _chunk_index_record(c: _ChunkIndex) -> bytes:
        offsets = b''.join(_u16(cid) + _u64(o) for cid, o in c.index_offsets.items())
        return _record(OP_CHUNK_INDEX, _u64(c.start_ns) + _u64(c.end_ns) + _u64(c.offset)
                       + _u64(c.length) + _u32(len(offsets)) + offsets + _u64(c.index_length)
                       + _str('') + _u64(c.size) + _u64(c.size))


# --- reading without the summary --------------------------------------------------------------
@dataclass(frozen=True)
class ScanChannel:
    id: int
    topic: str
    msgtype: str
    msgdef: str
    encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True)
class ScanChunk:
    offset: int           # of the chunk's records inside the file (after the chunk header)
    size: int
    start_ns: int
    end_ns: int
    counts: dict[int, int]
    verified: bool        # False when the writer left its CRC at 0


@dataclass
class McapScan:
    """What a record-by-record read of an MCAP file found (see the module doc)."""

    path: Path
    channels: dict[int, ScanChannel] = field(default_factory=dict)
    chunks: list[ScanChunk] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    ended: bool = False          # a data-end record or footer was reached

    @classmethod
    def read(cls, path: str | Path) -> McapScan:
        scan = cls(Path(path))
        with scan.path.open('rb') as f:
            if f.read(len(MAGIC)) != MAGIC:
                raise ValueError(f'{scan.path} is not an MCAP file (no MCAP magic at its start)')
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
                scan._walk(memoryview(m))
        return scan

    def _walk(self, m: memoryview) -> None:
        schemas: dict[int, tuple[str, str]] = {}
        pos, end = 8, len(m)
        try:
            while pos < end:
                if end - pos < 9:
                    self._lost(pos, end, 'the file ends inside a record header')
                    return
                op = m[pos]
                (length,) = struct.unpack_from('<Q', m, pos + 1)
                body_at, nxt = pos + 9, pos + 9 + length
                if op in (OP_DATA_END, OP_FOOTER):
                    self.ended = True
                    return
                known = OP_HEADER <= op <= OP_DATA_END + 1 or op >= 0x80
                if nxt > end or not known:
                    where = ('the file ends inside a record' if known
                             else 'bytes that are no MCAP record')
                    resync = self._next_chunk(m, pos + 1)
                    self._lost(pos, resync, where)
                    pos = resync
                    continue
                body = m[body_at:nxt]
                if op in (OP_SCHEMA, OP_CHANNEL):
                    self._definition(op, body, schemas)
                elif op == OP_CHUNK:
                    problem = self._chunk(body, body_at, schemas)
                    if problem:
                        self.problems.append(f'chunk at byte {pos}: {problem}; its messages '
                                             'are left out')
                pos = nxt
        except (struct.error, ValueError, UnicodeDecodeError) as exc:
            self._lost(pos, end, f'an unreadable record ({exc})')

    def _lost(self, start: int, stop: int, why: str) -> None:
        if stop > start:
            self.problems.append(f'{stop - start} bytes from byte {start}: {why}')

    def _definition(self, op: int, body: memoryview, schemas: dict[int, tuple[str, str]]
                    ) -> None:
        if op == OP_SCHEMA:
            sid, rest = struct.unpack_from('<H', body)[0], body[2:]
            name, rest = _read_str(rest)
            _, rest = _read_str(rest)
            data, _ = _read_bytes(rest)
            schemas[sid] = (name, bytes(data).decode())
        else:
            cid, sid = struct.unpack_from('<HH', body)
            topic, rest = _read_str(body[4:])
            encoding, rest = _read_str(rest)
            meta = _read_map(rest)
            name, text = schemas.get(sid, ('', ''))
            self.channels[cid] = ScanChannel(cid, topic, name, text, encoding, meta)

    def _chunk(self, body: memoryview, body_at: int, schemas: dict[int, tuple[str, str]]
               ) -> str | None:
        start_ns, end_ns, size, crc = struct.unpack_from('<QQQI', body)
        compression, rest = _read_str(body[28:])
        if compression:
            return f'compression {compression!r} is not read here'
        (n,) = struct.unpack_from('<Q', rest)
        records = rest[8:8 + n]
        if n != size or len(records) != n:
            return 'its sizes do not agree'
        if crc and zlib.crc32(records) != crc:
            return 'CRC mismatch (the data changed after it was written)'
        counts: dict[int, int] = defaultdict(int)
        for op, rec in _records(records):      # rosbags' own writer puts definitions in chunks
            if op == OP_MESSAGE:
                counts[struct.unpack_from('<H', rec)[0]] += 1
            elif op in (OP_SCHEMA, OP_CHANNEL):
                self._definition(op, rec, schemas)
        unknown = set(counts) - set(self.channels)
        if unknown:
            return f'messages of channels {sorted(unknown)} that no channel record defines'
        offset = body_at + (len(body) - len(rest)) + 8
        self.chunks.append(ScanChunk(offset, n, start_ns, end_ns, dict(counts), bool(crc)))
        return None

    @staticmethod
    def _next_chunk(m: memoryview, pos: int) -> int:
        """The offset of the next whole chunk with a good CRC after ``pos`` (or the end)."""
        raw = m.obj if isinstance(m.obj, (bytes, mmap.mmap)) else bytes(m)
        end = len(m)
        while True:
            pos = raw.find(bytes([OP_CHUNK]), pos)
            if pos < 0 or end - pos < 9 + 40:
                return end
            (length,) = struct.unpack_from('<Q', m, pos + 1)
            if pos + 9 + length <= end:
                body = m[pos + 9:pos + 9 + length]
                try:
                    _, _, size, crc = struct.unpack_from('<QQQI', body)
                    compression, rest = _read_str(body[28:])
                    (n,) = struct.unpack_from('<Q', rest)
                    if (not compression and n == size and crc and len(rest) == 8 + n
                            and zlib.crc32(rest[8:]) == crc):
                        return pos
                except (struct.error, ValueError, UnicodeDecodeError):
                    pass
            pos += 1

    # --- results ------------------------------------------------------------------------------
    def counts(self) -> dict[int, int]:
        total: dict[int, int] = defaultdict(int)
        for c in self.chunks:
            for cid, n in c.counts.items():
                total[cid] += n
        return dict(total)

    def message_count(self) -> int:
        return sum(self.counts().values())

    def messages(self, channel_ids: Iterable[int] | None = None
                 ) -> Iterator[tuple[int, int, bytes]]:
        """(channel id, log time ns, data) of the kept chunks, in time order."""
        wanted = None if channel_ids is None else set(channel_ids)
        chunks = [c for c in self.chunks
                  if wanted is None or any(cid in wanted for cid in c.counts)]
        with self.path.open('rb') as f:
            def one(c: ScanChunk):
                yield (c.start_ns, -1, 0, b'')       # lets heapq.merge start it unread
                f.seek(c.offset)
                records = f.read(c.size)
                got = sorted((t, k, cid, data) for k, (cid, t, data)
                             in enumerate(_messages(memoryview(records)))
                             if wanted is None or cid in wanted)
                yield from got
            for t, k, cid, data in heapq.merge(*(one(c) for c in chunks)):
                if k >= 0:
                    yield cid, t, data


def _records(records: memoryview) -> Iterator[tuple[int, memoryview]]:
    """(opcode, body) of the records one after another in a chunk's records."""
    pos, end = 0, len(records)
    while pos < end:
        op = records[pos]
        (length,) = struct.unpack_from('<Q', records, pos + 1)
        if pos + 9 + length > end:
            raise ValueError('a record runs past the end of its chunk')
        yield op, records[pos + 9:pos + 9 + length]
        pos += 9 + length


def _messages(records: memoryview) -> Iterator[tuple[int, int, bytes]]:
    for op, body in _records(records):
        if op == OP_MESSAGE:
            cid, _, log_time = struct.unpack_from('<HIQ', body)
            yield cid, log_time, bytes(body[22:])


def _read_str(view: memoryview) -> tuple[str, memoryview]:
    raw, rest = _read_bytes(view)
    return bytes(raw).decode(), rest


def _read_bytes(view: memoryview) -> tuple[memoryview, memoryview]:
    (n,) = struct.unpack_from('<I', view)
    if 4 + n > len(view):
        raise ValueError('a field runs past the end of its record')
    return view[4:4 + n], view[4 + n:]


def _read_map(view: memoryview) -> dict[str, str]:
    body, _ = _read_bytes(view)
    out = {}
    while len(body):
        k, body = _read_str(body)
        v, body = _read_str(body)
        out[k] = v
    return out
