"""The four servo schemes as ROS-free laws: measurements in, six joint velocities out.

Each law turns the tracked object (image position of its centre, plus depth or a second
camera) and the joint positions into joint velocities [m/s, rad/s] on the prismatic stages
j1–j3; the revolute joints are never driven by a servo law. The node clamps the result.

- ``HomographyCentering`` — the calibration paper: e = q_t − c in the camera frame (the image
  error times the pixel size, the depth error from focus against the reference's depth),
  TCP velocity −λ ⁰R_c e mapped onto the stages by the kinematic model.
- ``OptimalIbvs`` — the IBVS paper's optimal controller on a 2 × k image Jacobian of the
  driven stages, either fixed (``ibvs_calibrated``, from the affine camera calibration) or
  estimated online (``ibvs_uncalibrated``, recursive least squares).
- ``StereoPbvs`` — the stereo paper: the object's 3-D position in camera 1 from both cameras,
  q̇ = −λ (c1 M_w)⁻¹ (s − s*).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sem_core.kinematics import KinematicModel
from visual_servo_node.control import (
    RlsJacobian,
    StereoCalibration,
    centering_velocity,
    optimal_control,
    pbvs_velocity,
)

__all__ = ['Command', 'HomographyCentering', 'OptimalIbvs', 'StereoPbvs', 'image_to_camera']

PRISMATIC = [0, 1, 2]


def image_to_camera(uv: np.ndarray, size: tuple[int, int], pixel_size: float) -> np.ndarray:
    """Image position [px] → (x, y) in the camera frame [m] (origin at the image centre;
    x along the columns, y along the rows, z along the viewing direction)."""
    w, h = size
    return (np.asarray(uv, dtype=float) - [(w - 1) / 2, (h - 1) / 2]) * pixel_size


@dataclass
class Command:
    qdot: np.ndarray            # 6 joint velocities
    error: np.ndarray           # error in the camera (1) frame [m], 3 values
    error_px: float             # image error norm [px]
    # the part of qdot that does not come from the depth error (None: all of it): what the
    # play crossing follows, the depth from focus being noise frame to frame
    qdot_image: np.ndarray | None = None


def _six(prismatic_velocity: np.ndarray, idx=PRISMATIC) -> np.ndarray:
    out = np.zeros(6)
    out[idx] = prismatic_velocity
    return out


class HomographyCentering:
    def __init__(self, model: KinematicModel, R_base_cam: np.ndarray, gain: float,
                 depth_gain: float, max_step: float = math.inf):
        self.model, self.R = model, np.asarray(R_base_cam, dtype=float)
        self.gain, self.depth_gain = gain, depth_gain
        self.max_step = max_step

    def command(self, centre_px, target_px, pixel_size: float, q: np.ndarray,
                depth_error: float | None, qdot: np.ndarray | None = None,
                period: float | None = None) -> Command:
        """``qdot``: measured joint velocities; the TCP motion the revolute joints cause
        (by the kinematic model) is compensated on the stages as a feed-forward, so that the
        feedback only corrects the model's error (the calibration paper: "the revolute axes
        are commanded independently, and the translations ... maintain the object at
        center")."""
        e_px = np.asarray(centre_px, dtype=float) - np.asarray(target_px, dtype=float)
        e = np.array([*(e_px * pixel_size), 0.0 if depth_error is None else depth_error])
        _, A = self.model.prismatic_map(q)
        # A sampled loop with a frame of delay rings when λT nears 1: with slow frames (a
        # loaded machine, a high real-time factor) the gain is capped at max_step per frame.
        gain = self.gain if not period else min(self.gain, self.max_step / period)
        v = centering_velocity(e * [1.0, 1.0, self.depth_gain], gain, self.R, A)
        v_depth = centering_velocity(e * [0.0, 0.0, self.depth_gain], gain, self.R, A)
        if qdot is not None:
            rev = [i for i in range(6) if i not in PRISMATIC]
            v_rev = self.model.jacobian(q)[:3, rev] @ np.asarray(qdot, dtype=float)[rev]
            v = v - np.linalg.solve(A, v_rev)
        return Command(_six(v), e, float(np.hypot(*e_px)), _six(v - v_depth))


class OptimalIbvs:
    """u = −(T Jᵀ Q T J + L)⁻¹ T Jᵀ Q (f − f*) with u in units of ``step_unit`` image pixels
    per frame period (converted to m/s with the frame period and the mean pixel size that J
    itself implies), so that the paper's Q and L weigh alike at every magnification and
    frame rate: the loop moves the same fraction of the error per frame on a 33 Hz camera and
    on a 17 Hz SEM."""

    def __init__(self, J0: np.ndarray, joints: list[int], Q: np.ndarray, L: np.ndarray,
                 step_unit: float, rls: RlsJacobian | None = None):
        self.J = np.asarray(J0, dtype=float)
        if self.J.shape != (2, len(joints)):
            raise ValueError(f'the image Jacobian must be 2 × {len(joints)}, not '
                             f'{self.J.shape[0]} × {self.J.shape[1]}')
        self.joints, self.Q, self.L = list(joints), Q, L
        self.step_unit = step_unit
        self.rls = rls

    def metres_per_unit(self, T: float) -> float:
        """m/s of one unit of u: ``step_unit`` px per frame period T at J's pixel size."""
        s = np.linalg.svd(self.J, compute_uv=False)
        return self.step_unit / T * 2.0 / max(s[0] + s[-1], 1e-30)

    def command(self, centre_px, target_px, q: np.ndarray, t: float, T: float,
                pixel_size: float, next_target_px=None) -> Command:
        """``next_target_px`` is f*(k+1), the target one frame period later (eq. 16; the
        current target when it does not move)."""
        f, f_star = np.asarray(centre_px, dtype=float), np.asarray(target_px, dtype=float)
        f_next = f_star if next_target_px is None else np.asarray(next_target_px, dtype=float)
        e = f - f_star
        if self.rls is not None:
            self.J = self.rls.update(np.asarray(q)[self.joints], e, f_star, t)
        unit = self.metres_per_unit(T)
        u = optimal_control(self.J * unit, f - f_next, T, self.Q, self.L)
        return Command(_six(u * unit, self.joints), np.array([*(e * pixel_size), 0.0]),
                       float(np.hypot(*e)))


class StereoPbvs:
    def __init__(self, model: KinematicModel, calibration: StereoCalibration, gain: float):
        self.model, self.calib, self.gain = model, calibration, gain

    def position(self, c1_xy, c2_xy) -> np.ndarray:
        return self.calib.position(c1_xy, c2_xy)

    def command(self, c1_xy, c2_xy, s_star: np.ndarray, q: np.ndarray,
                pixel_size: float) -> Command:
        s = self.position(c1_xy, c2_xy)
        _, A = self.model.prismatic_map(q)
        v = pbvs_velocity(s, s_star, self.gain, self.calib.c1_M_w, A)
        e = s - np.asarray(s_star, dtype=float)
        return Command(_six(v), e, float(np.hypot(*e[:2]) / pixel_size))
