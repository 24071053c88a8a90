"""Rigid transforms (numpy): poses as rotation matrix + translation, quaternions (x, y, z, w)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    'Pose',
    'matrix_from_quat',
    'quat_from_matrix',
    'rot_x',
    'rot_y',
    'rot_z',
    'rpy_matrix',
]


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) · Ry(pitch) · Rx(roll) (REP-103 fixed-axis roll, pitch, yaw)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def matrix_from_quat(q: Sequence[float]) -> np.ndarray:
    x, y, z, w = (float(v) for v in q)
    n = x * x + y * y + z * z + w * w
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f'not a rotation quaternion: {tuple(q)}')
    s = 2.0 / n
    return np.array([
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ])


def quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0."""
    m = np.asarray(r, dtype=float)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = s / 4
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    u = np.array(q)
    u /= np.linalg.norm(u)
    return u if u[3] >= 0 else -u


@dataclass(frozen=True)
class Pose:
    """x_parent = R · x_child + p."""

    R: np.ndarray
    p: np.ndarray

    @staticmethod
    def identity() -> Pose:
        return Pose(np.eye(3), np.zeros(3))

    @staticmethod
    def from_xyz_rpy(xyz: npt.ArrayLike = (0.0, 0.0, 0.0),
                     rpy: npt.ArrayLike = (0.0, 0.0, 0.0)) -> Pose:
        r = np.asarray(rpy, dtype=float)
        return Pose(rpy_matrix(r[0], r[1], r[2]), np.asarray(xyz, dtype=float))

    @staticmethod
    def from_quat(xyz: Sequence[float], quat_xyzw: Sequence[float]) -> Pose:
        return Pose(matrix_from_quat(quat_xyzw), np.asarray(xyz, dtype=float))

    @staticmethod
    def from_matrix(m: np.ndarray) -> Pose:
        m = np.asarray(m, dtype=float)
        return Pose(m[:3, :3].copy(), m[:3, 3].copy())

    def matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.R
        m[:3, 3] = self.p
        return m

    def quat(self) -> np.ndarray:
        return quat_from_matrix(self.R)

    def __matmul__(self, other: Pose) -> Pose:
        return Pose(self.R @ other.R, self.R @ other.p + self.p)

    def inverse(self) -> Pose:
        return Pose(self.R.T, -self.R.T @ self.p)

    def apply(self, pts: np.ndarray) -> np.ndarray:
        """Transform points (..., 3)."""
        return np.asarray(pts) @ self.R.T + self.p
