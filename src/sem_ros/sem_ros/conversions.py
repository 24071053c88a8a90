"""Message <-> value conversions shared by the nodes (the array side is ``sem_core.image``)."""

from __future__ import annotations

import importlib

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import Image

from sem_core.image import ImageError, array_to_fields, image_to_array

__all__ = ['ImageError', 'image_msg', 'image_to_array', 'message_type', 'stamp_ns', 'to_stamp']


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
