"""The messages the bag round-trip test sends: fully determined by topic and index."""

from __future__ import annotations

import numpy as np

IMAGE, JOINTS, VALUE = '/test/image', '/test/joints', '/test/value'
TOPICS = {IMAGE: 'sensor_msgs/msg/Image', JOINTS: 'sensor_msgs/msg/JointState',
          VALUE: 'std_msgs/msg/Float64'}
SIZE = 512
NAMES = ['j1', 'j2', 'j3', 'j4', 'j5', 'j6']


def image_data(i: int) -> np.ndarray:
    return ((np.arange(SIZE * SIZE, dtype=np.int64) + 7 * i) % 251).astype(np.uint8)


def joint_values(i: int) -> tuple[list[float], list[float]]:
    pos = [1e-6 * i * (k + 1) for k in range(6)]
    vel = [-1e-7 * i + k for k in range(6)]
    return pos, vel


def value(i: int) -> float:
    return 0.25 * i + 0.125


def gap_s(k: int) -> float:
    """Spacing before the k-th message of the interleaved stream (alternating 4 and 12 ms)."""
    return 0.004 if k % 2 == 0 else 0.012
