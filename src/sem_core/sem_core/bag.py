"""rosbag2 (MCAP storage) reading and writing on top of `rosbags`, without rclpy.

Messages travel as CDR bytes exactly as rclpy serialises them, so a recorder stores what it
received and a player publishes what it read, with no deserialisation on the hot path. Type
definitions and RIHS01 type-description hashes come from the ROS 2 Jazzy type store; types that
store does not know are loaded from the ``.msg`` files of the installed interface packages.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg

from sem_core.mcap import CHUNK_SECONDS, MAGIC, McapScan, McapStorage

__all__ = [
    'BagError',
    'BagMessage',
    'BagReader',
    'BagWriter',
    'TopicSummary',
    'deserialize',
    'known_type',
    'serialize',
]


class BagError(Exception):
    """A bag cannot be opened, read or written; the message is one line for the user."""


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    stamp_ns: int
    data: bytes


@dataclass(frozen=True)
class TopicSummary:
    name: str
    msgtype: str
    count: int


@functools.cache
def _store():
    return get_typestore(Stores.ROS2_JAZZY)


def _share_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / 'share' for p in prefixes]


def _register_from_share(msgtype: str, seen: set[str]) -> bool:
    """Load ``pkg/msg/Name`` and the types it uses from installed .msg files."""
    store = _store()
    if msgtype in store.fielddefs:
        return True
    if msgtype in seen:
        return False
    seen.add(msgtype)
    parts = msgtype.split('/')
    if len(parts) != 3:
        return False
    pkg, kind, name = parts
    for share in _share_dirs():
        path = share / pkg / kind / f'{name}.msg'
        if path.is_file():
            types = get_types_from_msg(path.read_text(), msgtype)
            break
    else:
        return False
    for _, fields in types.values():
        for _, desc in fields:
            for nested in _nested_names(desc):
                if not _register_from_share(nested, seen):
                    return False
    store.register(types)
    return True


def _nested_names(desc) -> Iterator[str]:
    kind, payload = desc
    if kind.name == 'NAME':
        yield payload
    elif kind.name in ('ARRAY', 'SEQUENCE'):
        yield from _nested_names(payload[0])


def known_type(msgtype: str) -> bool:
    """True when the type's definition is available (Jazzy store or installed .msg file)."""
    return _register_from_share(msgtype, set())


def type_hash(msgtype: str) -> str:
    """RIHS01 type-description hash of a known type."""
    if not known_type(msgtype):
        raise BagError(f'unknown message type {msgtype}')
    return _store().hash_rihs01(msgtype)


def deserialize(data: bytes | memoryview, msgtype: str):
    """CDR bytes to a rosbags message object (plain dataclasses, numpy arrays)."""
    if not known_type(msgtype):
        raise BagError(f'unknown message type {msgtype}')
    return _store().deserialize_cdr(data, msgtype)


def serialize(message, msgtype: str) -> bytes:
    """A rosbags message object to CDR bytes (what rclpy would send)."""
    return bytes(_store().serialize_cdr(message, msgtype))


def message_class(msgtype: str):
    """The rosbags dataclass of a message type, to build messages without ROS."""
    if not known_type(msgtype):
        raise BagError(f'unknown message type {msgtype}')
    return _store().types[msgtype]


class _Rosbag2Writer(Writer):
    """rosbags' rosbag2 writer (metadata.yaml, connections) over the crash-safe MCAP storage."""

    STORAGE_PLUGINS = {StoragePlugin.MCAP: McapStorage}  # noqa: RUF012 (rosbags' own)


class BagWriter:
    """Write a rosbag2 bag (MCAP storage, metadata.yaml) topic by topic.

    The output directory must not exist yet and its parent must be writable; both are checked
    when the writer is created, so a recorder fails before it subscribes to anything. The MCAP
    file is written by ``sem_core.mcap.McapStorage``: what a killed writer leaves is readable up
    to its last closed chunk (``close_older_than`` bounds how old that is), and every chunk
    carries a CRC.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'output {self.path} already exists; choose a new directory')
        parent = self.path.parent if str(self.path.parent) else Path('.')
        probe = parent
        while not probe.exists():
            probe = probe.parent
        if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
            raise BagError(f'output {self.path} is not writable '
                           f'({probe} is not a writable directory)')
        self._writer = _Rosbag2Writer(self.path, version=Writer.VERSION_LATEST,
                                      storage_plugin=StoragePlugin.MCAP)
        self._connections: dict[str, Connection] = {}
        self.counts: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self._open = False

    def open(self) -> None:
        try:
            self._writer.open()
        except Exception as exc:
            raise BagError(f'cannot create bag {self.path}: {exc}') from None
        self._open = True

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def add_topic(self, topic: str, msgtype: str, digest: str | None = None,
                  qos: Sequence[Qos] = ()) -> None:
        """Declare a topic; ``digest`` is the RIHS01 hash announced by its publishers."""
        if not self._open:
            raise BagError('bag not open')
        if topic in self._connections:
            return
        if not known_type(msgtype):
            raise BagError(f'no definition for message type {msgtype} of topic {topic}')
        msgdef, _ = _store().generate_msgdef(msgtype, ros_version=2)
        rihs01 = digest or _store().hash_rihs01(msgtype)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=rihs01, offered_qos_profiles=list(qos))
        self.counts[topic] = 0
        self.types[topic] = msgtype

    def write(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        self._writer.write(self._connections[topic], int(stamp_ns), data)
        self.counts[topic] += 1

    def close_older_than(self, seconds: float = CHUNK_SECONDS) -> None:
        """Write out the open chunk when its first message is ``seconds`` old."""
        storage = self._writer.storage
        if self._open and isinstance(storage, McapStorage):
            storage.close_older_than(seconds)

    def close(self) -> None:
        """Finalise the MCAP file and write metadata.yaml."""
        if self._open:
            self._writer.close()
            self._open = False

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class BagReader:
    """Read a rosbag2 bag directory; every failure becomes a one-line BagError.

    A bag whose MCAP file did not end (its writer was killed: no footer, often no metadata.yaml)
    is read record by record instead (``sem_core.mcap.McapScan``): every whole chunk with a good
    CRC is kept, and ``recovered`` says what was read and what was lost. A closed bag is read by
    rosbags, which checks each chunk's CRC as it reads it; ``scan=True`` reads a closed bag
    record by record too, leaving out damaged chunks (what ``sem_bag recover`` does).
    """

    def __init__(self, path: str | os.PathLike, *, scan: bool = False):
        scan_closed = scan
        self.path = Path(path)
        self.recovered: str | None = None     # what was read of a bag that was not closed
        self.scan: McapScan | None = None      # the record-by-record read, when there was one
        if not self.path.exists():
            raise BagError(f'no bag at {self.path}')
        mcaps = sorted(self.path.glob('*.mcap')) if self.path.is_dir() else []
        has_metadata = (self.path / 'metadata.yaml').is_file()
        if not has_metadata and not mcaps:
            raise BagError(f'{self.path} is not a rosbag2 bag (no metadata.yaml)')
        if has_metadata and all(_ended(p) for p in mcaps) and not scan_closed:
            try:
                self._reader = Reader(self.path)
                self._reader.open()
            except Exception as exc:
                raise BagError(f'cannot read bag {self.path}: {_one_line(exc)}') from None
            return
        if len(mcaps) != 1:
            raise BagError(f'cannot read bag {self.path}: it did not end and holds '
                           f'{len(mcaps)} MCAP files')
        try:
            found = McapScan.read(mcaps[0])
        except (OSError, ValueError) as exc:
            raise BagError(f'cannot read bag {self.path}: {_one_line(exc)}') from None
        lost = '; '.join(found.problems) or 'nothing lost'
        if not found.message_count() and found.problems:
            raise BagError(f'bag {self.path} is damaged and holds no whole chunk: {lost}')
        self.scan = found
        if has_metadata and found.ended:
            return
        missing = 'no metadata.yaml, no MCAP footer' if not has_metadata else 'no MCAP footer'
        self.recovered = (f'bag {self.path} was not closed ({missing}): read '
                          f'{found.message_count()} messages from {len(found.chunks)} whole '
                          f'chunks; {lost}')

    @property
    def start_ns(self) -> int:
        if self.scan is not None:
            return min((c.start_ns for c in self.scan.chunks), default=0)
        return self._reader.start_time

    @property
    def end_ns(self) -> int:
        if self.scan is not None:
            return max((c.end_ns + 1 for c in self.scan.chunks), default=0)
        return self._reader.end_time

    def topics(self) -> list[TopicSummary]:
        if self.scan is not None:
            counts = self.scan.counts()
            by_topic: dict[str, TopicSummary] = {}
            for ch in self.scan.channels.values():
                old = by_topic.get(ch.topic)
                n = counts.get(ch.id, 0) + (old.count if old else 0)
                by_topic[ch.topic] = TopicSummary(ch.topic, ch.msgtype, n)
            return [by_topic[k] for k in sorted(by_topic)]
        return [TopicSummary(name, info.msgtype or '', info.msgcount)
                for name, info in sorted(self._reader.topics.items())]

    def digests(self) -> dict[str, str]:
        if self.scan is not None:
            return {ch.topic: ch.metadata.get('type_description_hash')
                    or (type_hash(ch.msgtype) if known_type(ch.msgtype) else '')
                    for ch in self.scan.channels.values()}
        return {c.topic: c.digest for c in self._reader.connections}

    def offered_qos(self) -> dict[str, list[Qos]]:
        if self.scan is not None:
            out = {}
            for ch in self.scan.channels.values():
                try:
                    out[ch.topic] = parse_qos(ch.metadata.get('offered_qos_profiles', ''))
                except Exception:
                    out[ch.topic] = []
            return out
        return {c.topic: list(getattr(c.ext, 'offered_qos_profiles', []))
                for c in self._reader.connections}

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages in time order, optionally only on ``topics``."""
        wanted = set(topics) if topics is not None else None
        try:
            if self.scan is not None:
                chans = {cid: ch for cid, ch in self.scan.channels.items()
                         if wanted is None or ch.topic in wanted}
                for cid, stamp, data in self.scan.messages(chans):
                    if cid in chans:
                        yield BagMessage(chans[cid].topic, chans[cid].msgtype, stamp, data)
                return
            conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
            for conn, stamp, data in self._reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, stamp, bytes(data))
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f'bag {self.path} is damaged: {_one_line(exc)}') from None

    def close(self) -> None:
        if self.scan is None:
            self._reader.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _ended(path: Path) -> bool:
    """True when an MCAP file ends with its footer's magic (its writer closed it)."""
    try:
        with path.open('rb') as f:
            if f.seek(0, 2) < 2 * len(MAGIC):
                return False
            f.seek(-len(MAGIC), 2)
            return f.read() == MAGIC
    except OSError:
        return False


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
