"""The four servo schemes as ROS-free laws: measurements in, six joint velocities out.

Every law has one interface, ``command(Measurement) -> Command``: the tracked object at one
frame of camera 1 (image position of its centre and the target, plus depth or a second
camera), the joint positions at that frame's time, and the frame's timing, turned into joint
velocities [m/s, rad/s] on the prismatic stages j1–j3; the revolute joints are never driven
by a servo law. The node clamps the result.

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
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from sem_core.kinematics import KinematicModel
from visual_servo_node.camera_calibration import AffineCamera, StereoCalibration
from visual_servo_node.control import (
    RlsJacobian,
    centering_velocity,
    optimal_control,
    pbvs_velocity,
)

__all__ = ['Command', 'HomographyCentering', 'Measurement', 'OptimalIbvs', 'ServoLaw',
           'StereoPbvs', 'build_law', 'image_to_camera']

PRISMATIC = [0, 1, 2]


def image_to_camera(uv: np.ndarray, size: tuple[int, int], pixel_size: float) -> np.ndarray:
    """Image position [px] → (x, y) in the camera frame [m] (origin at the image centre;
    x along the columns, y along the rows, z along the viewing direction)."""
    w, h = size
    return (np.asarray(uv, dtype=float) - [(w - 1) / 2, (h - 1) / 2]) * pixel_size


@dataclass
class Measurement:
    """What a law sees at one frame of camera 1."""

    centre: np.ndarray                  # the tracked object's centre [px]
    target: np.ndarray                  # where it is to be, f* [px]
    q: np.ndarray                       # joint positions at the frame's time
    pixel_size: float                   # [m/px]
    t: float = 0.0                      # the frame's stamp [s]
    period: float | None = None         # the frame period [s]
    next_target: np.ndarray | None = None   # f*(k+1), one period later (a moving target)
    depth_error: float | None = None    # centring: depth from focus − the reference's [m]
    qdot: np.ndarray | None = None      # measured joint velocities (centring feed-forward)
    cameras_xy: tuple[np.ndarray, np.ndarray] | None = None   # pbvs: c1, c2 (x, y) [m]
    target_3d: np.ndarray | None = None     # pbvs: s*, camera 1 frame [m]


class ServoLaw(Protocol):
    def command(self, m: Measurement) -> Command: ...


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

    def command(self, m: Measurement) -> Command:
        """``m.qdot``: measured joint velocities; the TCP motion the revolute joints cause
        (by the kinematic model) is compensated on the stages as a feed-forward, so that the
        feedback only corrects the model's error (the calibration paper: "the revolute axes
        are commanded independently, and the translations ... maintain the object at
        center"). ``m.depth_error`` None: the depth axis is held."""
        q, qdot, period = m.q, m.qdot, m.period
        e_px = np.asarray(m.centre, dtype=float)[:2] - np.asarray(m.target, dtype=float)[:2]
        e = np.array([*(e_px * m.pixel_size), 0.0 if m.depth_error is None else m.depth_error])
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

    def command(self, m: Measurement) -> Command:
        """``m.next_target`` is f*(k+1), the target one frame period later (eq. 16; the
        current target when it does not move); ``m.period`` is needed."""
        if not m.period:
            raise ValueError('IBVS needs the frame period')
        T = m.period
        f = np.asarray(m.centre, dtype=float)[:2]
        f_star = np.asarray(m.target, dtype=float)[:2]
        f_next = f_star if m.next_target is None else \
            np.asarray(m.next_target, dtype=float)[:2]
        e = f - f_star
        if self.rls is not None:
            self.J = self.rls.update(np.asarray(m.q)[self.joints], e, f_star, m.t)
        unit = self.metres_per_unit(T)
        u = optimal_control(self.J * unit, f - f_next, T, self.Q, self.L)
        return Command(_six(u * unit, self.joints), np.array([*(e * m.pixel_size), 0.0]),
                       float(np.hypot(*e)))


class StereoPbvs:
    def __init__(self, model: KinematicModel, calibration: StereoCalibration, gain: float):
        self.model, self.calib, self.gain = model, calibration, gain

    def position(self, c1_xy, c2_xy) -> np.ndarray:
        return self.calib.position(c1_xy, c2_xy)

    def command(self, m: Measurement) -> Command:
        """``m.cameras_xy``: the object in both cameras' frames [m]; ``m.target_3d``: s*."""
        if m.cameras_xy is None or m.target_3d is None:
            raise ValueError('PBVS needs both cameras\' positions and a 3-D target')
        s = self.position(*m.cameras_xy)
        _, A = self.model.prismatic_map(m.q)
        v = pbvs_velocity(s, m.target_3d, self.gain, self.calib.c1_M_w, A)
        e = s - np.asarray(m.target_3d, dtype=float)
        return Command(_six(v), e, float(np.hypot(*e[:2]) / m.pixel_size))


def build_law(mode: str, p: Mapping[str, Any], model: KinematicModel, camera_file: Path,
              stereo_file: Path) -> ServoLaw:
    """The law of ``mode`` from the node's parameters ``p``, the robot model and the camera
    calibration files; raises ValueError (or OSError for a file) when it cannot be built."""
    if mode == 'center_homography':
        return HomographyCentering(model, model.R_base_cam(), p['gain'], p['depth_gain'],
                                   p['max_step'])
    if mode == 'pbvs_stereo':
        return StereoPbvs(model, StereoCalibration.load(stereo_file), p['gain'])
    joints = [int(j) for j in p['ibvs_joints']]
    if not joints or any(j not in (0, 1, 2) for j in joints):
        raise ValueError('ibvs_joints must be indices among 0, 1, 2')
    L = np.diag(np.array(p['l_weights'], dtype=float)[:len(joints)])
    if L.shape != (len(joints), len(joints)):
        raise ValueError(f'l_weights needs {len(joints)} values')
    Q = np.diag(np.array(p['q_weights'], dtype=float))
    init = list(p['initial_jacobian'])
    if mode == 'ibvs_uncalibrated' and any(init):
        J0 = np.array(init, dtype=float)
        if J0.size != 2 * len(joints) or not np.all(np.isfinite(J0)):
            raise ValueError(f'initial_jacobian needs 2 × {len(joints)} finite values')
        J0 = J0.reshape(2, len(joints))
    else:
        J0 = AffineCamera.load(camera_file).J[:, joints]
    rls = None
    if mode == 'ibvs_uncalibrated':
        rls = RlsJacobian(J0, p['rls_forgetting'], p['rls_p0'], model.play[joints])
    return OptimalIbvs(J0, joints, Q, L, p['step_unit'], rls)
