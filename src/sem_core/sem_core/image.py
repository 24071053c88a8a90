"""The one conversion between sensor_msgs/Image fields and numpy arrays (and the scale bar
drawn on a frame, by the lab page and the reports alike).

Works on any object with the fields of sensor_msgs/Image (an rclpy message, a rosbags message
or a plain namespace), so that nodes, replay tools and offline analysis share it without ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ['ENCODINGS', 'ImageError', 'ImageFields', 'array_to_fields', 'bin_down',
           'binning_for', 'image_to_array', 'scale_bar']

# encoding -> (dtype, channels)
ENCODINGS: dict[str, tuple[np.dtype, int]] = {
    'mono8': (np.dtype(np.uint8), 1),
    '8UC1': (np.dtype(np.uint8), 1),
    'mono16': (np.dtype(np.uint16), 1),
    '16UC1': (np.dtype(np.uint16), 1),
    '32FC1': (np.dtype(np.float32), 1),
    '64FC1': (np.dtype(np.float64), 1),
}


class ImageError(ValueError):
    """An image message that cannot be read as the array it claims to be."""


@dataclass(frozen=True)
class ImageFields:
    """The data fields of a sensor_msgs/Image (header excluded)."""

    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: bytes


def image_to_array(msg, encodings: tuple[str, ...] | None = None) -> np.ndarray:
    """Return the image as a (height, width) array; raises ImageError with the reason.

    ``encodings`` restricts what the caller accepts (e.g. only ``('mono8', 'mono16')``).
    The array is a view on the message buffer where possible; copy it before mutating.
    """
    enc = msg.encoding
    if enc not in ENCODINGS or (encodings is not None and enc not in encodings):
        allowed = ', '.join(encodings or ENCODINGS)
        raise ImageError(f'unsupported encoding {enc!r} (accepted: {allowed})')
    dtype, channels = ENCODINGS[enc]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise ImageError(f'empty image {width}x{height}')
    row = width * channels * dtype.itemsize
    if step < row:
        raise ImageError(f'step {step} shorter than a row of {row} bytes')
    buf = msg.data
    if isinstance(buf, np.ndarray):
        buf = buf.tobytes() if buf.dtype != np.uint8 else buf
    size = len(buf)
    if size != step * height:
        raise ImageError(f'data has {size} bytes, expected step*height = {step * height}')
    raw = np.frombuffer(buf, dtype=np.uint8).reshape(height, step)[:, :row]
    dt = dtype.newbyteorder('>' if msg.is_bigendian else '<')
    arr = raw.view(dt) if raw.flags.c_contiguous else np.ascontiguousarray(raw).view(dt)
    arr = arr.reshape(height, width)
    return arr.astype(dtype, copy=False) if dt != dtype else arr


def array_to_fields(arr: np.ndarray, encoding: str) -> ImageFields:
    """Pack a 2-D array into Image fields of ``encoding`` (values must fit the dtype)."""
    if encoding not in ENCODINGS:
        raise ImageError(f'unsupported encoding {encoding!r}')
    dtype, _ = ENCODINGS[encoding]
    arr = np.asarray(arr)
    if arr.ndim != 2:
        raise ImageError(f'expected a 2-D array, got shape {arr.shape}')
    if arr.dtype != dtype:
        raise ImageError(f'{encoding} needs dtype {dtype}, got {arr.dtype}')
    data = np.ascontiguousarray(arr, dtype=dtype.newbyteorder('<')).tobytes()
    h, w = arr.shape
    return ImageFields(h, w, encoding, 0, w * dtype.itemsize, data)


def binning_for(width: int, height: int, max_side: int) -> int:
    """The smallest whole binning that brings the longer side to at most ``max_side``."""
    return max(1, -(-max(int(width), int(height)) // max(1, int(max_side))))


def bin_down(image: np.ndarray, k: int) -> np.ndarray:
    """The frame averaged over ``k`` × ``k`` blocks (a grey (h, w) array, its dtype kept,
    rounded; the last rows and columns that fill no block are dropped): a pixel of the result
    is exactly ``k`` pixels of the frame, so its pixel size is ``k`` times the frame's."""
    a = np.asarray(image)
    if a.ndim != 2 or a.size == 0:
        raise ValueError(f'a frame of shape {a.shape} is not a grey image')
    k = int(k)
    if k <= 1:
        return a
    h, w = a.shape[0] // k, a.shape[1] // k
    if h == 0 or w == 0:
        raise ValueError(f'a {a.shape[1]}×{a.shape[0]} frame is smaller than a {k}×{k} bin')
    blocks = a[:h * k, :w * k].reshape(h, k, w, k)
    mean = blocks.mean(axis=(1, 3), dtype=np.float32)
    if np.issubdtype(a.dtype, np.integer):
        return np.rint(mean).astype(a.dtype)
    return mean.astype(a.dtype)


SCALE_BAR_STEPS = (1.0, 2.0, 5.0)


def scale_bar(pixel_size: float, width_px: int, fraction: float = 0.2) -> dict | None:
    """A scale bar about ``fraction`` of the frame wide: the largest 1-2-5 length [m] not
    longer than that, its length in pixels of the frame and its label; None without a
    pixel size."""
    if not (pixel_size > 0 and math.isfinite(pixel_size) and width_px > 0):
        return None
    target = fraction * width_px * pixel_size
    exp = math.floor(math.log10(target))
    length = max(n * 10.0 ** exp for n in SCALE_BAR_STEPS if n * 10.0 ** exp <= target)
    return {'length': length, 'pixels': length / pixel_size, 'label': _si_length(length)}


def _si_length(m: float) -> str:
    for unit, scale in (('mm', 1e-3), ('µm', 1e-6), ('nm', 1e-9)):
        if m >= scale:
            return f'{m / scale:g} {unit}'
    return f'{m * 1e12:g} pm'
