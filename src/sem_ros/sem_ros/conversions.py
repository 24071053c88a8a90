"""Message <-> value conversions shared by the nodes (the array side is ``sem_core.image``)."""

from __future__ import annotations

import importlib

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import Image

from sem_core.image import ImageError, array_to_fields, image_to_array

__all__ = ['ImageError', 'JointStateError', 'image_msg', 'image_to_array', 'joint_vectors',
           'message_type', 'stamp_ns', 'to_stamp']


class JointStateError(ValueError):
    """A sensor_msgs/JointState that does not give the joints asked for; says why."""


def joint_vectors(msg, names) -> tuple[np.ndarray, np.ndarray | None]:
    """(positions, velocities or None) of the joints ``names``, in that order, read by name
    from a sensor_msgs/JointState (the one way every node reads /joint_states). Raises
    JointStateError when a name is missing, the lists disagree in length or a position is
    not finite; velocities are None unless given for every joint and finite."""
    got = list(msg.name)
    if len(got) != len(msg.position):
        raise JointStateError(f'joint_states with {len(got)} names and {len(msg.position)} '
                              'positions')
    missing = [n for n in names if n not in got]
    if missing:
        raise JointStateError(f'joint_states without {", ".join(missing)} (names {got})')
    idx = [got.index(n) for n in names]
    q = np.array([msg.position[i] for i in idx], dtype=float)
    if not np.all(np.isfinite(q)):
        raise JointStateError(f'joint_states with non-finite positions {q.tolist()}')
    qd = None
    if len(msg.velocity) == len(got):
        v = np.array([msg.velocity[i] for i in idx], dtype=float)
        qd = v if np.all(np.isfinite(v)) else None
    return q, qd


def image_msg(arr: np.ndarray, encoding: str, stamp: Time, frame_id: str) -> Image:
    f = array_to_fields(arr, encoding)
    msg = Image(height=f.height, width=f.width, encoding=f.encoding,
                is_bigendian=f.is_bigendian, step=f.step)
    msg.data = f.data
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    return msg


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def message_type(name: str):
    """The Python class of ``pkg/msg/Name`` (raises ImportError or AttributeError)."""
    pkg, kind, cls = name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), cls)
