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

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg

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


class BagWriter:
    """Write a rosbag2 bag (MCAP storage, metadata.yaml) topic by topic.

    The output directory must not exist yet and its parent must be writable; both are checked
    when the writer is created, so a recorder fails before it subscribes to anything.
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
        self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                              storage_plugin=StoragePlugin.MCAP)
        self._connections: dict[str, object] = {}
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
    """Read a rosbag2 bag directory; every failure becomes a one-line BagError."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'no bag at {self.path}')
        if not (self.path / 'metadata.yaml').is_file():
            raise BagError(f'{self.path} is not a rosbag2 bag (no metadata.yaml)')
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as exc:
            raise BagError(f'cannot read bag {self.path}: {_one_line(exc)}') from None

    @property
    def start_ns(self) -> int:
        return self._reader.start_time

    @property
    def end_ns(self) -> int:
        return self._reader.end_time

    def topics(self) -> list[TopicSummary]:
        return [TopicSummary(name, info.msgtype or '', info.msgcount)
                for name, info in sorted(self._reader.topics.items())]

    def digests(self) -> dict[str, str]:
        return {c.topic: c.digest for c in self._reader.connections}

    def offered_qos(self) -> dict[str, list[Qos]]:
        return {c.topic: list(c.ext.offered_qos_profiles) for c in self._reader.connections}

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages in time order, optionally only on ``topics``."""
        wanted = set(topics) if topics is not None else None
        conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        try:
            for conn, stamp, data in self._reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, stamp, bytes(data))
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f'bag {self.path} is damaged: {_one_line(exc)}') from None

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
