"""The optical-microscope mode of the simulated camera (the IBVS and stereo papers)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sem_camera_node.backends.sim import SimBackend, SimSettings, VirtualClock
from sem_core.transforms import Pose

ROOT = Path(__file__).resolve().parents[1]
BASE = Pose.from_xyz_rpy([-8.3753665999056e-3, -6.324634062253367e-3, 50.566971630474017e-3],
                         [0.0, math.pi / 2, 0.0])


def optical(tcp=None, **kw):
    s = dict(magnification=1.59, working_distance=49.8e-3, brightness=0.05, contrast=1.0,
             hysteresis=0.0, drift_rate=0.0, scan_jitter=0.0, instrument='optical',
             pixel_pitch=9.9e-6, numerical_aperture=0.035, gaussian_noise=2.0, robot_base=BASE)
    s.update(kw)
    return SimBackend(SimSettings(ROOT / 'config' / 'scenes' / 'microcube.yaml', **s),
                      VirtualClock(), tcp)


def test_pixel_size_frame_period_and_object_position():
    cam = optical()
    assert cam.pixel_size(640) == 9.9e-6 / 1.59
    assert cam.frame_period(640, 480, 1e-7) == 1.0 / 33.0
    acq = cam.acquire(320, 240, 1e-7)
    assert acq.truth['object_u'] == 159.5 and acq.truth['object_v'] == 119.5
    img = acq.image.astype(float)
    # the 400 µm cube (64 px) is brighter than the table around it
    assert img[100:140, 140:180].mean() > img[:40, :40].mean() + 20


def test_shallow_depth_of_field_blurs_a_defocused_object():
    def sharpness(wd):
        img = optical(working_distance=wd, gaussian_noise=0.0).acquire(320, 240, 1e-7).image
        win = img[100:140, 140:180].astype(float)
        return float(np.mean(np.diff(win, axis=1) ** 2))
    focused, far = sharpness(49.8e-3), sharpness(49.8e-3 + 3e-3)
    assert focused > 3 * far


def test_gaussian_noise_has_its_rms():
    a = optical(gaussian_noise=4.0, seed=1).acquire(320, 240, 1e-7).image.astype(float)
    b = optical(gaussian_noise=4.0, seed=2).acquire(320, 240, 1e-7).image.astype(float)
    d = (a - b)[:40, :40]                          # flat table: only the noise differs
    assert abs(d.std() / math.sqrt(2) - 4.0) < 0.5


def test_radial_distortion_moves_an_off_axis_object_outward():
    """κ₁ > 0 (pincushion): the cube, 1 mm off the axis, is drawn and reported farther out."""
    from sem_core.kinematics import KinematicModel
    true = KinematicModel.load(ROOT / 'config' / 'robot_true.yaml')
    q = np.zeros(6)
    q[0] = 1e-3                                    # j1 moves the object along the image x
    M = true.tcp_pose(q).homogeneous

    def centroid(img):
        _, xs = np.nonzero(img > 0.5 * (int(img.max()) + int(np.median(img))))
        return xs.mean()

    runs = {}
    for k in (0.0, 5e4):
        acq = optical(tcp=lambda t: Pose.from_matrix(M), kappa1=k).acquire(640, 480, 1e-7)
        runs[k] = (acq.truth['object_u'], centroid(acq.image))
    (u0, c0), (u1, c1) = runs[0.0], runs[5e4]
    assert u0 > 400                                  # off axis, to the right
    r = (u0 - 319.5) * 9.9e-6                        # on the sensor [m]
    assert abs((u1 - 319.5) - (u0 - 319.5) * (1 + 5e4 * r * r)) < 1e-6
    assert c1 - c0 > 0.5 * (u1 - u0) > 1.0          # the image moved outward too
