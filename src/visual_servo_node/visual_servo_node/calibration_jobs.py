"""The two camera calibrations of the visual servo, as ROS-free jobs fed with joints and frames.

- ``AffineCalibrationJob`` (``ibvs_calibrated``): the robot carries the grid target along a
  serpentine of small j1/j2 steps and then a few j3 steps; at each set-point the grid points
  are detected, and the affine camera (2 × 3 image Jacobian of j1–j3) is fitted to them.
- ``StereoCalibrationJob`` (``pbvs_stereo``): the robot visits points of a planned 3-D path
  while both cameras track the object; the tracked positions and the TCP positions from the
  robot's own sensors (nominal forward kinematics) give the camera-to-world transforms.

The node drives the walk (position set-points), feeds /joint_states and frames, and calls
``finish`` when ``walk.done``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sem_core.kinematics import KinematicModel
from visual_servo_node.acquisition import StageWalk
from visual_servo_node.camera_calibration import (
    AffineCamera,
    StereoCalibration,
    detect_points,
    fit_affine_camera,
    serpentine,
)

__all__ = ['AffineCalibrationJob', 'StereoCalibrationJob', 'stereo_path']

TOLERANCE = np.array([0.2e-6, 0.2e-6, 0.2e-6, 1e-4, 1e-4, 1e-4])


def _prismatic(q0: np.ndarray, d: np.ndarray) -> np.ndarray:
    q = np.array(q0, dtype=float)
    q[:3] += d
    return q


class AffineCalibrationJob:
    def __init__(self, q0: np.ndarray, grid: int, step: float, approach: float,
                 pattern: str, z_steps: int = 3, settle: float = 0.05):
        self.q0 = np.asarray(q0, dtype=float)
        self.step, self.pattern = step, pattern
        path = [np.array([dx, dy, 0.0]) for dx, dy in serpentine(grid, step)]
        last = path[-1]
        path += [last + np.array([0.0, 0.0, k * step]) for k in range(1, z_steps + 1)]
        self.displacements = path
        approach_vec = np.zeros(6)
        approach_vec[:3] = -approach
        self.walk = StageWalk([_prismatic(self.q0, d) for d in path], approach_vec, TOLERANCE,
                              settle)
        self.pixel_size: float | None = None

    def frame(self, frame_start: float, image: np.ndarray, pixel_size: float) -> bool:
        self.pixel_size = pixel_size
        return self.walk.frame(frame_start, detect_points(image, self.pattern))

    def finish(self) -> AffineCamera:
        q = [s[0][:3] - self.q0[:3] for s in self.walk.samples]
        dets = [s[1] for s in self.walk.samples]
        if min((len(d) for d in dets), default=0) < 3:
            raise ValueError('the grid target is not in view (fewer than 3 grid points in a '
                             'frame)')
        match_px = 1.5 * self.step / (self.pixel_size or self.step)
        try:
            return fit_affine_camera(q, dets, self.pattern, match_px)
        except ValueError as exc:
            counts = ', '.join(str(len(d)) for d in dets)
            raise ValueError(f'{exc} (grid points per frame: {counts})') from None

    @staticmethod
    def save(result: AffineCamera, path: Path) -> tuple[str, dict]:
        """The camera file written; (what to log, status values)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        result.save(path)
        return (f'affine camera: pixel size {result.pixel_size * 1e6:.4f} µm, axis rotation '
                f'{math.degrees(result.rotation):.3f}°, residual {result.residual_px:.3f} px '
                f'({result.points} points × {result.frames} frames) -> {path}',
                {'pixel_size': result.pixel_size, 'residual_px': result.residual_px})


def stereo_path(n: int, half_range: float, seed: int = 0) -> list[np.ndarray]:
    """n points in a cube of ±half_range, ordered by nearest neighbour from the centre (short
    moves, so the trackers follow), the first at the centre."""
    rng = np.random.default_rng(seed)
    pts = [np.zeros(3), *rng.uniform(-half_range, half_range, (max(n - 1, 0), 3))]
    order = [pts.pop(0)]
    while pts:
        d = [np.linalg.norm(p - order[-1]) for p in pts]
        order.append(pts.pop(int(np.argmin(d))))
    return order


class StereoCalibrationJob:
    def __init__(self, q0: np.ndarray, model: KinematicModel, n: int, half_range: float,
                 approach: float, seed: int = 0, settle: float = 0.05, starts: int = 20):
        self.q0, self.model, self.starts = np.asarray(q0, dtype=float), model, starts
        approach_vec = np.zeros(6)
        approach_vec[:3] = -approach
        self.walk = StageWalk([_prismatic(self.q0, d) for d in stereo_path(n, half_range, seed)],
                              approach_vec, TOLERANCE, settle)

    def frame(self, frame_start: float, c1_xy: np.ndarray, c2_xy: np.ndarray) -> bool:
        return self.walk.frame(frame_start, (np.array(c1_xy), np.array(c2_xy)))

    def finish(self) -> StereoCalibration:
        world = np.array([self.model.tcp_position(q) for q, _ in self.walk.samples])
        c1 = np.array([d[0] for _, d in self.walk.samples])
        c2 = np.array([d[1] for _, d in self.walk.samples])
        if len(world) < 6:
            raise ValueError(f'only {len(world)} stereo samples (need 6)')
        self.data = {'c1_xy': c1, 'c2_xy': c2, 'world': world}
        return StereoCalibration.fit(c1, c2, world, starts=self.starts)

    def save(self, result: StereoCalibration, path: Path) -> tuple[str, dict]:
        """The stereo file written, and its samples beside it (.npz); (what to log, status
        values)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        n = len(self.walk.samples)
        result.save(path, n)
        np.savez(path.with_suffix('.npz'), c1_xy=self.data['c1_xy'], c2_xy=self.data['c2_xy'],
                 world=self.data['world'])
        return (f'stereo calibration: residuals {result.residual[0] * 1e6:.3f} / '
                f'{result.residual[1] * 1e6:.3f} µm r.m.s. over {n} points -> {path}',
                {'residual_m': max(result.residual)})
