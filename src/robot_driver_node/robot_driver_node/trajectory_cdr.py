"""A trajectory_msgs/JointTrajectory read straight from its CDR bytes into arrays (ROS-free).

rclpy's conversion of a 10 000-point trajectory builds 10 000 point objects and 40 000 arrays
(about 0.1 s, then 0.08 s more to turn them into arrays): five such trajectories a second
took a core of the robot's process, and its control loop waited for the interpreter. Here the
points' layout is read once and every point's numbers are taken as strided numpy views, in
about a millisecond; a trajectory whose points differ in their arrays' lengths is read point
by point.

CDR as ROS 2 writes it (XCDR1, plain): a 4-byte encapsulation header, then the fields, each
aligned to its own size from the end of the header. A JointTrajectoryPoint is four
sequences of float64 (a uint32 count, then the values aligned to 8) and a Duration (int32,
uint32); whether a sequence's values need 4 bytes of padding depends on where the point
starts, so the layout repeats with every point or every second point (after, at most, a
first point of the other phase).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

__all__ = ['MalformedTrajectory', 'TrajectoryData', 'parse_joint_trajectory']

_FIELDS = 4            # positions, velocities, accelerations, effort


class MalformedTrajectory(ValueError):
    """Bytes that are not a JointTrajectory; the message is one line for the log."""


@dataclass
class TrajectoryData:
    stamp_ns: int                       # header.stamp
    frame_id: str
    joint_names: list[str]
    times: np.ndarray                   # (k,) time_from_start [s]
    positions: np.ndarray | list[np.ndarray]   # (k, n), or k rows where their lengths differ
    velocities: np.ndarray | list[np.ndarray]  # the same ((k, 0): none given)


class _Reader:
    def __init__(self, raw: bytes | memoryview):
        self.buf = memoryview(raw).cast('B')
        if len(self.buf) < 4:
            raise MalformedTrajectory(f'{len(self.buf)} bytes: no CDR header')
        kind = bytes(self.buf[:2])
        if kind == b'\x00\x01':
            self.order = '<'
        elif kind == b'\x00\x00':
            self.order = '>'
        else:
            raise MalformedTrajectory(f'CDR encapsulation {kind.hex()} is not plain CDR')
        self.base = 4                   # alignment counts from here
        self.pos = 4

    def align(self, n: int) -> None:
        self.pos += (-(self.pos - self.base)) % n

    def take(self, fmt: str, size: int, align: int):
        self.align(align)
        if self.pos + size > len(self.buf):
            raise MalformedTrajectory(f'ends at byte {len(self.buf)} inside a field at '
                                      f'{self.pos}')
        value = struct.unpack_from(self.order + fmt, self.buf, self.pos)
        self.pos += size
        return value

    def u32(self) -> int:
        return self.take('I', 4, 4)[0]

    def string(self) -> str:
        n = self.u32()
        if n == 0 or self.pos + n > len(self.buf):
            raise MalformedTrajectory(f'a string of {n} bytes at {self.pos} does not fit')
        text = bytes(self.buf[self.pos:self.pos + n - 1])
        self.pos += n
        return text.decode('utf-8', errors='replace')

    def doubles(self) -> np.ndarray:
        n = self.u32()
        if n == 0:
            return np.zeros(0)
        self.align(8)
        if self.pos + 8 * n > len(self.buf):
            raise MalformedTrajectory(f'a sequence of {n} doubles at {self.pos} does not fit')
        out = np.frombuffer(self.buf, dtype=self.order + 'f8', count=n, offset=self.pos)
        self.pos += 8 * n
        return out.astype(float)

    def point(self) -> tuple[float, np.ndarray, np.ndarray]:
        fields = [self.doubles() for _ in range(_FIELDS)]
        sec, nanosec = self.take('iI', 8, 4)
        return sec + nanosec * 1e-9, fields[0], fields[1]


def _layout(r: _Reader, start: int) -> tuple[list[int], list[int], int]:
    """Offsets (from the point's start) of the four counts and of the Duration, the counts,
    and the point's size, for a point at ``start``."""
    r.pos = start
    counts, offsets = [], []
    for _ in range(_FIELDS):
        r.align(4)
        offsets.append(r.pos - start)
        n = r.u32()
        counts.append(n)
        if n:
            r.align(8)
            r.pos += 8 * n
    r.align(4)
    offsets.append(r.pos - start)
    r.pos += 8
    return offsets, counts, r.pos - start


def _strided(r: _Reader, dtype: str, offset: int, shape: tuple[int, ...],
             strides: tuple[int, ...]) -> np.ndarray:
    return np.ndarray(shape, dtype=np.dtype(r.order + dtype), buffer=r.buf, offset=offset,
                      strides=strides)


def _regular(r: _Reader, start: int, k: int):
    """All k points read as views, if they repeat the layout of the first two; else None."""
    offsets_a, counts_a, size_a = _layout(r, start)
    if k == 1:
        period, phases = size_a, [(0, offsets_a)]
        counts = counts_a
    else:
        offsets_b, counts_b, size_b = _layout(r, start + size_a)
        if counts_b != counts_a:
            return None
        period = size_a + size_b
        if period % 8:
            return None
        phases = [(0, offsets_a), (size_a, offsets_b)]
        counts = counts_a
    end = start + period * (k // 2) + (size_a if k % 2 else 0) if k > 1 else start + size_a
    if end > len(r.buf):
        raise MalformedTrajectory(f'{k} points need {end} bytes, the message has '
                                  f'{len(r.buf)}')
    times = np.empty(k)
    fields = [np.empty((k, counts[f])) for f in range(2)]      # positions, velocities
    step = period if k > 1 else size_a
    for phase, (shift, offsets) in enumerate(phases):
        m = (k - phase + len(phases) - 1) // len(phases)      # points of this phase
        if m == 0:
            continue
        at = start + shift
        for f in range(_FIELDS):
            n = _strided(r, 'u4', at + offsets[f], (m,), (step,))
            if np.any(n != counts[f]):
                return None
        sec = _strided(r, 'i4', at + offsets[_FIELDS], (m,), (step,))
        nsec = _strided(r, 'u4', at + offsets[_FIELDS] + 4, (m,), (step,))
        times[phase::len(phases)] = sec + nsec * 1e-9
        for f in range(2):
            if counts[f]:
                first = offsets[f] + 4
                first += (-(at + first - r.base)) % 8
                fields[f][phase::len(phases)] = _strided(r, 'f8', at + first,
                                                         (m, counts[f]), (step, 8))
    return times, fields[0], fields[1]


def parse_joint_trajectory(raw: bytes | memoryview) -> TrajectoryData:
    """The trajectory in ``raw`` (CDR as a subscription with ``raw=True`` hands it over)."""
    r = _Reader(raw)
    sec, nanosec = r.take('iI', 8, 4)
    frame_id = r.string()
    names = [r.string() for _ in range(r.u32())]
    k = r.u32()
    if k > (len(r.buf) - r.pos) // 24:          # a point is at least 24 bytes
        raise MalformedTrajectory(f'{k} points cannot fit in {len(r.buf)} bytes')
    start = r.pos
    regular = _regular(r, start, k) if k else (np.zeros(0), np.zeros((0, 0)), np.zeros((0, 0)))
    if regular is None and k > 1:
        # a first point that ends 4 bytes off the others' phase, then every point alike
        r.pos = start
        head = r.point()
        rest = _regular(r, r.pos, k - 1)
        if rest is not None and len(head[1]) == rest[1].shape[1] and \
                len(head[2]) == rest[2].shape[1]:
            regular = (np.concatenate([[head[0]], rest[0]]), np.vstack([head[1], rest[1]]),
                       np.vstack([head[2], rest[2]]))
    if regular is None:
        r.pos = start
        points = [r.point() for _ in range(k)]
        regular = (np.array([p[0] for p in points]), [p[1] for p in points],
                   [p[2] for p in points])
    times, positions, velocities = regular
    return TrajectoryData(sec * 1_000_000_000 + nanosec, frame_id, names, times, positions,
                          velocities)
