"""The camera calibrations (ROS-free): the affine camera from a grid target moved by known
stage displacements (the IBVS paper), and the stereo pair's camera-to-world transforms
(``StereoCalibration``, the stereo paper: Levenberg–Marquardt against the robot's own sensors,
weight 0.001 on the unobservable depth, best of 20 random starts; the depth of camera 1 by
the pseudo-inverse A⁺B).

For parallel (weak-perspective) projection a stage displacement Δq moves every target point
by the same image displacement J Δq, where J (2 × 3, pixels per metre of each prismatic
joint) holds the magnification / pixel size, the image-axis rotation and the camera-to-base
rotation. Frames are taken along a serpentine path of small steps, so that each point is
matched to its nearest neighbour in the previous frame; J and every point's reference
position are then fitted by linear least squares, and the residual is the feature
localisation error. Grid points are circle centroids (``circles``) or square corners
(``squares``, sub-pixel corners): the IBVS paper's comparison, in which circles win because
a symmetric blur does not move a centroid but does move a corner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from sem_core.yamlfile import write_yaml

__all__ = ['AffineCamera', 'StereoCalibration', 'detect_points', 'fit_affine_camera',
           'serpentine']


def detect_points(img: np.ndarray, pattern: str, min_area: int = 12) -> np.ndarray:
    """(n, 2) grid points: circle centroids or square corners, in pixels."""
    u8 = img if img.dtype == np.uint8 else cv2.normalize(img, None, 0, 255,
                                                         cv2.NORM_MINMAX).astype(np.uint8)
    blur = cv2.GaussianBlur(u8, (0, 0), 1.0)
    _, binary = cv2.threshold(blur, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary)
    h, w = img.shape
    keep = []
    for k in range(1, n):
        x, y, bw, bh, area = stats[k]
        if area < min_area or x == 0 or y == 0 or x + bw >= w or y + bh >= h:
            continue                           # too small, or cut by the frame edge
        keep.append(k)
    if pattern == 'circles':
        f = u8.astype(np.float64)
        out = []
        for k in keep:                         # grey-weighted centroid of each blob
            ys, xs = np.nonzero(labels == k)
            wgt = f[ys, xs] - f[ys, xs].min() + 1.0
            out.append([np.sum(xs * wgt) / wgt.sum(), np.sum(ys * wgt) / wgt.sum()])
        return np.array(out, dtype=np.float64).reshape(-1, 2)
    corners = []
    for k in keep:
        mask = (labels == k).astype(np.uint8)
        cs, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        poly = cv2.approxPolyDP(cs[0], 0.1 * cv2.arcLength(cs[0], True), True)
        if len(poly) == 4:
            corners.extend(poly.reshape(-1, 2).tolist())
    if not corners:
        return np.zeros((0, 2))
    pts = np.array(corners, dtype=np.float32).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 0.01)
    cv2.cornerSubPix(u8, pts, (4, 4), (-1, -1), crit)
    return pts.reshape(-1, 2).astype(np.float64)


def serpentine(n: int, step: float) -> list[tuple[float, float]]:
    """An n × n grid of (Δq1, Δq2) displacements, visited row by row in alternate
    directions, centred on zero."""
    half = (n - 1) / 2
    path = []
    for r in range(n):
        cols = range(n) if r % 2 == 0 else range(n - 1, -1, -1)
        path += [((c - half) * step, (r - half) * step) for c in cols]
    return path


@dataclass
class AffineCamera:
    J: np.ndarray                  # (2, 3) px per m of j1, j2, j3
    residual_px: float             # r.m.s. of the fit
    points: int
    frames: int
    pattern: str

    @property
    def pixel_size(self) -> float:
        """Mean metres per pixel of the two stage axes seen in the image."""
        s = np.linalg.svd(self.J[:, :2], compute_uv=False)
        return float(2.0 / s.sum())

    @property
    def rotation(self) -> float:
        """Angle of the j1 axis in the image, from the image x axis [rad]."""
        return math.atan2(self.J[1, 0], self.J[0, 0])

    @property
    def residual_m(self) -> float:
        return self.residual_px * self.pixel_size

    def save(self, path: str | Path) -> None:
        doc = {'camera': {'pattern': self.pattern, 'frames': self.frames,
                          'points': self.points},
               'jacobian_px_per_m': np.asarray(self.J, dtype=float).tolist(),
               'pixel_size': self.pixel_size, 'rotation': self.rotation,
               'residual_rms_px': self.residual_px, 'residual_rms_m': self.residual_m}
        write_yaml(path, doc, 'Affine camera: image px per metre of the prismatic joints j1, '
                              'j2, j3 (visual_servo_node)')

    @staticmethod
    def load(path: str | Path) -> AffineCamera:
        doc = yaml.safe_load(Path(path).read_text())
        J = np.array(doc['jacobian_px_per_m'], dtype=float)
        if J.shape != (2, 3) or not np.all(np.isfinite(J)):
            raise ValueError(f'{path}: jacobian_px_per_m must be 2 × 3 finite numbers')
        cam = doc.get('camera', {})
        return AffineCamera(J, float(doc.get('residual_rms_px', math.nan)),
                            int(cam.get('points', 0)), int(cam.get('frames', 0)),
                            str(cam.get('pattern', '?')))


def fit_affine_camera(displacements: list[np.ndarray], detections: list[np.ndarray],
                      pattern: str, match_px: float) -> AffineCamera:
    """Fit J from frames along a path (consecutive frames a small step apart).

    ``match_px`` is the largest image motion between consecutive frames: the common shift
    is the median of nearest-neighbour offsets within it, and each point is then matched to
    the nearest detection within a quarter of it (at least 2 px) of its shifted position; a
    point seen in all frames gives one reference position p_i and n equations
    p_ik = p_i + J Δq_k.
    """
    tol = max(2.0, 0.25 * match_px)
    q = [np.asarray(d, dtype=float) for d in displacements]
    tracks = [[p] for p in detections[0]]              # per point: positions in frames 0..k
    alive = list(range(len(tracks)))
    for k in range(1, len(detections)):
        pts = detections[k]
        last = np.array([tracks[i][-1] for i in alive])
        shift = np.zeros(2)
        if len(pts) and len(last):
            d0 = np.linalg.norm(pts[None, :, :] - last[:, None, :], axis=2)
            near = d0.min(axis=1) < match_px
            if near.any():
                j = d0.argmin(axis=1)
                shift = np.median(pts[j[near]] - last[near], axis=0)
        still = []
        for i, p in zip(alive, last, strict=True):
            if len(pts) == 0:
                break
            d = np.linalg.norm(pts - (p + shift), axis=1)
            j = int(np.argmin(d))
            if d[j] < tol:
                tracks[i].append(pts[j])
                still.append(i)
        alive = still
    full = [tracks[i] for i in alive if len(tracks[i]) == len(detections)]
    if len(full) < 3:
        raise ValueError(f'only {len(full)} grid points were followed through all '
                         f'{len(detections)} frames')
    n, m = len(full), len(detections)
    # Unknowns: J (6) and p_i (2 n). Equations: 2 n m.
    A = np.zeros((2 * n * m, 6 + 2 * n))
    b = np.zeros(2 * n * m)
    row = 0
    for i, tr in enumerate(full):
        for k in range(m):
            for a in range(2):
                A[row, 3 * a:3 * a + 3] = q[k]
                A[row, 6 + 2 * i + a] = 1.0
                b[row] = tr[k][a]
                row += 1
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    res = A @ x - b
    return AffineCamera(x[:6].reshape(2, 3), float(np.sqrt(np.mean(res ** 2))), n, m, pattern)


# -- the stereo pair (the stereo paper) -----------------------------------------------------

def _transform(x: np.ndarray) -> np.ndarray:
    """4×4 from [rx, ry, rz (rotation vector), tx, ty, tz]."""
    # imported here: scipy costs the node's start about a second
    from scipy.spatial.transform import Rotation
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
    M[:3, 3] = x[3:]
    return M


@dataclass
class StereoCalibration:
    """c1 M_w and c2 M_w estimated from tracker positions and robot-sensor positions."""

    c1_M_w: np.ndarray
    c2_M_w: np.ndarray
    residual: tuple[float, float]          # r.m.s. image-plane residual of each camera [m]

    @property
    def c2_M_c1(self) -> np.ndarray:
        return self.c2_M_w @ np.linalg.inv(self.c1_M_w)

    @staticmethod
    def fit_camera(cam_xy: np.ndarray, world: np.ndarray, starts: int = 20,
                   depth_weight: float = 1e-3, seed: int = 0,
                   cam_z: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """c M_w minimising Σ Δᵀ C Δ, Δ = (c x, c y, c z) − c M_w w t, C = diag(1, 1, w_z).

        ``cam_xy``: (n, 2) tracker positions in the camera frame [m]; the camera's own depth
        is unknown (0, or ``cam_z`` once reconstructed, then weighted 1). Best of ``starts``
        Levenberg–Marquardt runs from random rotations.
        """
        cam = np.column_stack([cam_xy, np.zeros(len(cam_xy)) if cam_z is None else cam_z])
        weight = np.sqrt(np.array([1.0, 1.0, depth_weight if cam_z is None else 1.0]))
        world = np.asarray(world, dtype=float)
        scale = max(np.ptp(world, axis=0).max(), 1e-9)

        def residual(x):
            M = _transform(np.r_[x[:3], x[3:] * scale])
            pred = world @ M[:3, :3].T + M[:3, 3]
            return ((cam - pred) * weight).ravel() / scale

        if starts < 1:
            raise ValueError(f'starts must be at least 1, got {starts}')
        from scipy.optimize import least_squares
        from scipy.spatial.transform import Rotation
        rng = np.random.default_rng(seed)
        best = None
        for _ in range(starts):
            x0 = np.r_[Rotation.random(random_state=rng.integers(1 << 31)).as_rotvec(),
                       (cam.mean(0) - world.mean(0)) / scale]
            r = least_squares(residual, x0, method='lm', x_scale='jac', max_nfev=2000)
            if best is None or r.cost < best.cost:
                best = r
        assert best is not None                   # starts >= 1
        M = _transform(np.r_[best.x[:3], best.x[3:] * scale])
        pred = world @ M[:3, :3].T + M[:3, 3]
        rms = float(np.sqrt(np.mean((cam[:, :2] - pred[:, :2]) ** 2)))
        return M, rms

    @classmethod
    def fit(cls, c1_xy, c2_xy, world, starts: int = 20, seed: int = 0) -> StereoCalibration:
        M1, r1 = cls.fit_camera(c1_xy, world, starts, seed=seed)
        M2, r2 = cls.fit_camera(c2_xy, world, starts, seed=seed + 1)
        calib = cls(M1, M2, (r1, r2))
        # Refit camera 1 with its depth reconstructed from camera 2 (the paper's second pass).
        z1 = np.array([calib.depth(a, b) for a, b in zip(c1_xy, c2_xy, strict=True)])
        M1b, r1b = cls.fit_camera(c1_xy, world, starts, seed=seed + 2, cam_z=z1)
        return cls(M1b, M2, (r1b, r2))

    def depth(self, c1_xy: np.ndarray, c2_xy: np.ndarray) -> float:
        """c1 z from A z = B (eq. 10): the first two rows of c2 M_c1, by pseudo-inverse."""
        M = self.c2_M_c1
        A = M[:2, 2]
        B = np.asarray(c2_xy, dtype=float) - (M[:2, :2] @ np.asarray(c1_xy, dtype=float)
                                               + M[:2, 3])
        return float((np.linalg.pinv(A.reshape(2, 1)) @ B).item())

    def position(self, c1_xy, c2_xy) -> np.ndarray:
        """The object in camera 1's frame: (x, y, reconstructed z)."""
        return np.array([*c1_xy, self.depth(c1_xy, c2_xy)])

    def save(self, path: str | Path, points: int = 0) -> None:
        doc = {'c1_M_w': np.asarray(self.c1_M_w, dtype=float).tolist(),
               'c2_M_w': np.asarray(self.c2_M_w, dtype=float).tolist(),
               'residual_rms_m': [float(r) for r in self.residual], 'points': int(points)}
        write_yaml(path, doc, 'Stereo calibration: world (robot base) -> camera 1, camera 2 '
                              '(visual_servo_node, metres)')

    @staticmethod
    def load(path: str | Path) -> StereoCalibration:
        doc = yaml.safe_load(Path(path).read_text())
        mats = [np.array(doc[k], dtype=float) for k in ('c1_M_w', 'c2_M_w')]
        for k, M in zip(('c1_M_w', 'c2_M_w'), mats, strict=True):
            if M.shape != (4, 4) or not np.all(np.isfinite(M)):
                raise ValueError(f'{path}: {k} must be a finite 4 × 4 matrix')
        res = doc.get('residual_rms_m', [np.nan, np.nan])
        return StereoCalibration(mats[0], mats[1], (float(res[0]), float(res[1])))
