"""Visual-servo benchmarks: the four schemes closed on the simulated cameras and robot.

ROS-free and on a virtual clock (the same algorithms as visual_servo_node, the simulated
instrument and the simulated robot with its true kinematics, backlash and encoder noise): each
frame is rendered with the robot's pose at mid-frame, the command computed from it is applied
at the end of the frame (one frame of latency, as over ROS). The simulator's truth (the true
image position of the TCP) is the reference. Paper figures are printed beside ours.

  .venv/bin/python benchmarks/visual_servo.py [--quick] [--only NAME ...] [--calibrated MODEL.yaml]

Sections: calibration (affine camera, circles vs squares), micropositioning (Table III),
tracking (Tables IV-V), pbvs (stereo paper Table V), centring (rotation 75° with the nominal,
a point-link-calibrated and the true model, `--calibrated MODEL.yaml` for one's own; 20 µm jump),
compute (KLT + RANSAC per frame at 512², 100 features; image-to-command latency).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from calibration_node.point_link import PointLinkSolver, open_loop_error, synthetic_dataset
from robot_driver_node.backends.base import JointLimits
from robot_driver_node.backends.sim import SimRobot, SimRobotConfig
from sem_camera_node.backends.sim import SimBackend, SimSettings, VirtualClock
from sem_core.kinematics import KinematicModel
from sem_core.transforms import Pose
from visual_servo_node.calibration_jobs import (
    AffineCalibrationJob,
    StereoCalibrationJob,
)
from visual_servo_node.control import RlsJacobian, clamp
from visual_servo_node.servo import (
    HomographyCentering,
    Measurement,
    OptimalIbvs,
    StereoPbvs,
    image_to_camera,
)
from visual_servo_node.tracking import HomographyTracker
from visual_servo_node.trajectories import target_at

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / 'config' / 'scenes'
ROT_MAG, ROT_RADIUS = 4000.0, 30.0   # centring while rotating: magnification, feature radius
_SERVO = yaml.safe_load((ROOT / 'config' / 'visual_servo_node.yaml').read_text())[
    '/**']['ros__parameters']
CENTRE_256 = np.array([127.5, 127.5])          # the centre of a 256² frame [px]
UNIT = float(_SERVO['step_unit'])              # the node's defaults: px per frame of u
VMAX = np.array(_SERVO['max_velocity'], dtype=float)
GRID_ARGS = {'pitch': '300e-6', 'diameter': '150e-6', 'size': '200e-6', 'extent': '3e-3',
             'resolution': '5e-6', 'texture': '2e-3', 'z': '0.05', 'floor': '0.055'}


def _yaml(path: Path) -> dict:
    return yaml.safe_load(path.read_text())['/**']['ros__parameters']


def camera(cfg: dict, clock, tcp, scene=None, args=None, **over) -> SimBackend:
    c = {**cfg, **over}
    base, pose = c.get('robot_base_pose', [0.0] * 6), c.get('camera_pose', [0.0] * 6)
    s = SimSettings(SCENES / f'{scene or c["scene"]}.yaml', scene_args=args or {},
                    magnification=c['magnification'], working_distance=c['working_distance'],
                    brightness=c.get('brightness', 0.1), contrast=c.get('contrast', 0.2),
                    hysteresis=c.get('hysteresis', 5e-6), drift_rate=c.get('drift_rate', 1e-9),
                    stage_drift=c.get('stage_drift', 2e-9),
                    scan_jitter=c.get('scan_jitter', 5e-9), seed=c.get('seed', 0),
                    robot_base=Pose.from_xyz_rpy(base[:3], base[3:]),
                    camera_pose=Pose.from_xyz_rpy(pose[:3], pose[3:]),
                    instrument=c.get('instrument', 'sem'),
                    pixel_pitch=c.get('pixel_pitch', 9.9e-6),
                    numerical_aperture=c.get('numerical_aperture', 0.035),
                    kappa1=c.get('kappa1', 0.0), gaussian_noise=c.get('gaussian_noise', 2.0),
                    frame_period=1.0 / c.get('frame_rate', 33.0))
    return SimBackend(s, clock, tcp)


class Rig:
    """The simulated robot on a virtual clock, and cameras that see it."""

    def __init__(self, seed: int = 0):
        drv = _yaml(ROOT / 'config' / 'robot_driver_node.yaml')
        lim = JointLimits(np.array(drv['position_min']), np.array(drv['position_max']),
                          np.array(drv['continuous']), np.array(drv['max_velocity']),
                          np.array(drv['max_acceleration']))
        self.true = KinematicModel.load(ROOT / 'config' / 'robot_true.yaml')
        self.nominal = KinematicModel.load(ROOT / 'config' / 'robot_nominal.yaml')
        self.robot = SimRobot(self.true, SimRobotConfig(lim, seed=seed))
        self.clock = VirtualClock()
        self.robot.update(self.clock.now())

    def tcp(self, t: float) -> Pose:
        if t > (self.robot.t or -math.inf):
            self.robot.update(t)
        M = self.true.tcp_pose(self.robot.true_positions())
        return Pose.from_matrix(M.homogeneous)

    def q(self) -> np.ndarray:
        self.robot.update(self.clock.now())
        return self.robot.read()[0]

    def wait(self, dt: float) -> None:
        self.clock.t += dt
        self.robot.update(self.clock.now())

    def move_to(self, q: np.ndarray, timeout: float = 5.0) -> None:
        self.robot.move_absolute(np.asarray(q, dtype=float))
        t_end = self.clock.now() + timeout
        while self.clock.now() < t_end:
            self.wait(0.01)
            qm, qd = self.robot.read()
            if np.all(np.abs(qm[:3] - q[:3]) < 0.1e-6) and np.all(np.abs(qd[:3]) < 1e-6):
                return


def grab(cam: SimBackend, w: int, h: int):
    acq = cam.acquire(w, h, 180e-9)
    return acq.image, acq.truth, acq.stamp, acq.state.pixel_size


# -- calibration -----------------------------------------------------------------------------

def _optical(cfg: dict) -> bool:
    return cfg.get('instrument', 'sem') == 'optical'


def affine_calibration(cfg: dict, pattern: str, w=640, h=480, grid=5, step_px=4.8, seed=0):
    """The node's calibration walk on the grid target, ``step_px`` image pixels per step.
    Optical: the grid scaled to the zoom; SEM: the scene's own 6 µm-pitch grid."""
    rig = Rig(seed)
    scene = 'grid' if pattern == 'circles' else 'grid_squares'
    if _optical(cfg):
        scale = 1.59 / cfg['magnification']        # a finer target for a higher zoom
        args = {k: (v if k in ('z', 'floor') else f'{float(v) * scale:.6g}')
                for k, v in GRID_ARGS.items()
                if k != ('diameter' if pattern == 'squares' else 'size')}
        cam = camera(cfg, rig.clock, rig.tcp, scene=scene, args=args, working_distance=0.05)
    else:
        cam = camera(cfg, rig.clock, rig.tcp, scene=scene)
    q0 = rig.q()
    job = AffineCalibrationJob(q0, grid, step_px * cam.pixel_size(w), 5e-6, pattern,
                               settle=0.05)
    while not job.walk.done:
        rig.move_to(job.walk.setpoint())
        qm, qd = rig.robot.read()
        job.walk.joints(qm, qd, rig.clock.now())
        if job.walk.setpoint() is not None and job.walk.arrived:
            rig.wait(0.06)
            img, _, t, px = grab(cam, w, h)
            job.frame(t, img, px)
    return job.finish()


def section_calibration(cfgs, quick):
    print('\n## Affine camera calibration (grid target; IBVS paper Table II: circles beat '
          'squares, mean 3-D error 0.22 / 0.46 µm at 1×, 0.064 / 0.092 µm at 4×)')
    print('| zoom | pattern | pixel size µm (truth) | error % | axis rotation ° | residual px '
          '| residual µm | points × frames |')
    print('|---|---|---|---|---|---|---|---|')
    cams = {}
    for zoom, cfg in cfgs.items():
        for pattern in ('circles', 'squares'):
            t0 = time.perf_counter()
            cam = affine_calibration(cfg, pattern, grid=4 if quick else 6)
            truth = cfg['pixel_pitch'] / cfg['magnification']
            print(f'| {zoom} | {pattern} | {cam.pixel_size * 1e6:.4f} ({truth * 1e6:.4f}) | '
                  f'{(cam.pixel_size / truth - 1) * 100:+.2f} | '
                  f'{math.degrees(cam.rotation):+.3f} | {cam.residual_px:.3f} | '
                  f'{cam.residual_m * 1e6:.3f} | {cam.points} × {cam.frames} | '
                  f'<!-- {time.perf_counter() - t0:.0f} s -->')
            if pattern == 'circles':
                cams[zoom] = cam
    return cams


# -- image-based servoing ----------------------------------------------------------------------

def ibvs_run(cfg: dict, J_cal: np.ndarray, mode: str, shape: str, duration: float,
             size: float, period: float, w=640, h=480, seed=0, radius=None):
    """One IBVS run from the object at the image centre; returns per-frame records."""
    rig = Rig(seed)
    cam = camera(cfg, rig.clock, rig.tcp)
    img, tr, t, px = grab(cam, w, h)
    centre = ((w - 1) / 2, (h - 1) / 2)
    tracker = HomographyTracker(img, centre, radius or 0.6 * 200e-6 / px)
    Q, L = np.diag(_SERVO['q_weights']), np.diag(_SERVO['l_weights'])
    if mode == 'calibrated':
        law = OptimalIbvs(J_cal[:, :2], [0, 1], Q, L, UNIT)
    else:   # the nominal optics (pixel size) without any axis knowledge: 20 % off, no rotation
        J0 = np.eye(2) * 0.8 / cam.pixel_size(w)
        law = OptimalIbvs(J0, [0, 1], Q, L, UNIT, RlsJacobian(
            J0, float(_SERVO['rls_forgetting']), float(_SERVO['rls_p0']),
            rig.nominal.play[:2]))
    T = cam.frame_period(w, h, 180e-9)
    t0 = t
    rows = []
    while t - t0 < duration:
        img, tr, t, px = grab(cam, w, h)
        target = target_at(shape, t - t0, centre, size, period)
        c0 = time.perf_counter()
        res = tracker.update(img)
        if not res.ok:
            rig.robot.set_velocity(np.zeros(6))
            rows.append((t - t0, *target, tr['object_u'], tr['object_v'], math.nan))
            break
        q = rig.q()
        nxt = target_at(shape, t - t0 + T, centre, size, period)
        cmd = law.command(Measurement(np.asarray(res.centre), np.asarray(target), q, px, t, T,
                                      next_target=np.asarray(nxt)))
        rig.robot.set_velocity(clamp(cmd.qdot, VMAX))
        rows.append((t - t0, *target, tr['object_u'], tr['object_v'],
                     time.perf_counter() - c0))
    return np.array(rows), px


def step_metrics(rows: np.ndarray, px: float, step: float, band_px: float = 1.0):
    t, err = rows[:, 0], np.hypot(rows[:, 3] - rows[:, 1], rows[:, 4] - rows[:, 2])
    outside = np.nonzero(err > band_px)[0]
    ts = t[outside[-1] + 1] if len(outside) and outside[-1] + 1 < len(t) else (
        math.nan if len(outside) else t[0])
    last = rows[t >= t[-1] - 1.0]
    e = np.column_stack([last[:, 3] - last[:, 1], last[:, 4] - last[:, 2]]) * px * 1e6
    acc = float(np.hypot(*e.mean(axis=0)))
    prec = float(np.sqrt(np.sum(e.var(axis=0))))
    return ts, acc, prec


def section_micropositioning(cfgs, cams, quick):
    print('\n## Micropositioning, 50 px step (IBVS paper Table III; settling = last entry into '
          '±1 px of the target; accuracy = |mean error|, precision = r.m.s. spread over the '
          'final 1 s, truth)')
    print('| zoom | scheme | t_s s (paper) | accuracy µm (paper) | precision µm (paper) |')
    print('|---|---|---|---|---|')
    paper = {('1×', 'calibrated'): (0.80, 9.86, 2.71), ('4×', 'calibrated'): (0.45, 1.35, 0.57),
             ('1×', 'uncalibrated'): (1.6, 8.60, 3.65),
             ('4×', 'uncalibrated'): (1.6, 4.74, 1.92)}
    for zoom, cfg in cfgs.items():
        for mode in ('calibrated', 'uncalibrated'):
            rows, px = ibvs_run(cfg, cams[zoom].J, mode, 'step', 2.5, 50.0, 1e9)
            ts, acc, prec = step_metrics(rows, px, 50.0)
            p = paper[(zoom, mode)]
            print(f'| {zoom} | {mode} | {ts:.2f} ({p[0]}) | {acc:.2f} ({p[1]}) | '
                  f'{prec:.2f} ({p[2]}) |')
    # Once on the SEM: ×1000, 512², sphere (its beam gives the features), 180 ns dwell.
    sem = {**_yaml(ROOT / 'config' / 'sem_camera_node.yaml'), 'magnification': 1000.0}
    J = affine_calibration(sem, 'circles', 512, 512, grid=4 if quick else 6).J
    for mode in ('calibrated', 'uncalibrated'):
        rows, px = ibvs_run(sem, J, mode, 'step', 2.5, 50.0, 1e9, 512, 512, radius=40.0)
        ts, acc, prec = step_metrics(rows, px, 50.0)
        print(f'| SEM ×1000 ({px * 1e6:.3f} µm/px) | {mode} | {ts:.2f} | {acc:.3f} | '
              f'{prec:.3f} |')


def section_tracking(cfgs, cams, quick):
    print('\n## Trajectory tracking, 100 px shapes, 8 s per lap (IBVS paper Tables IV-V; '
          'accuracy = mean distance to the moving target, precision = its standard deviation, '
          'after the first second)')
    print('| zoom | scheme | square acc / prec µm (paper) | circle (paper) | sinusoid (paper) |')
    print('|---|---|---|---|---|')
    paper = {('1×', 'calibrated'): [(5.93, 2.28), (7.72, 1.40), (4.79, 2.37)],
             ('4×', 'calibrated'): [(1.47, 1.19), (1.57, 0.95), (1.12, 1.31)],
             ('1×', 'uncalibrated'): [(8.65, 2.70), (21.05, 2.90), (6.14, 2.74)],
             ('4×', 'uncalibrated'): [(1.64, 1.12), (3.30, 1.17), (1.17, 0.57)]}
    lap = 4.0 if quick else 8.0
    for zoom, cfg in cfgs.items():
        for mode in ('calibrated', 'uncalibrated'):
            cells = []
            for k, shape in enumerate(('square', 'circle', 'sinusoid')):
                rows, px = ibvs_run(cfg, cams[zoom].J, mode, shape, lap + 1.0, 100.0, lap)
                keep = rows[rows[:, 0] >= 1.0]
                d = np.hypot(keep[:, 3] - keep[:, 1], keep[:, 4] - keep[:, 2]) * px * 1e6
                pa = paper[(zoom, mode)][k]
                cells.append(f'{d.mean():.2f} / {d.std():.2f} ({pa[0]} / {pa[1]})')
            print(f'| {zoom} | {mode} | ' + ' | '.join(cells) + ' |')


# -- stereo PBVS -------------------------------------------------------------------------------

def section_pbvs(quick):
    print('\n## Two-camera PBVS (stereo paper Table V: λ = 0.1: −2.21, −4.11, 4.66 µm; '
          'λ = 0.05: −1.68, 0.64, −1.09 µm); λ per frame, gain = λ × frame rate')
    print('| λ | calibration residual µm (cam 1, cam 2) | Δx µm | Δy µm | Δz µm | time to '
          '1 µm s |')
    print('|---|---|---|---|---|---|')
    cfgs = [_yaml(ROOT / 'config' / 'optical' / f'stereo_cam{c}.yaml') for c in (1, 2)]
    w, h = 640, 480
    for lam in (0.1, 0.05):
        rig = Rig(3)
        cams = [camera(c, rig.clock, rig.tcp, seed=i) for i, c in enumerate(cfgs)]

        def both(cams=cams):
            out = []
            for cam in cams:
                img, tr, t, px = grab(cam, w, h)
                out.append((img, tr, t, px))
            return out

        frames = both()
        trackers = [HomographyTracker(f[0], ((w - 1) / 2, (h - 1) / 2), 120.0)
                    for f in frames]

        def track(frames, trackers=trackers):
            xy = []
            for trk, (img, _, _, px) in zip(trackers, frames, strict=True):
                r = trk.update(img)
                if not r.ok:
                    raise RuntimeError(f'stereo tracking lost: {r.reason}')
                xy.append(image_to_camera(r.centre, (w, h), px))
            return xy

        q0 = rig.q()
        job = StereoCalibrationJob(q0, rig.nominal, 16 if quick else 30, 150e-6, 5e-6,
                                   starts=5 if quick else 20)
        while not job.walk.done:          # at 0.2 mm/s, tracking every frame
            sp = job.walk.setpoint()
            cur = rig.q()
            d = sp - cur
            n = max(1, int(np.linalg.norm(d[:3]) / (0.2e-3 / 33)))
            for k in range(1, n + 1):
                rig.robot.move_absolute(cur + d * k / n)
                track(both())
            rig.move_to(sp)
            qm, qd = rig.robot.read()
            job.walk.joints(qm, qd, rig.clock.now())
            if job.walk.arrived:
                rig.wait(0.06)
            frames = both()
            xy = track(frames)
            job.frame(min(f[2] for f in frames), xy[0], xy[1])
        calib = job.finish()
        rig.move_to(q0)
        frames = both()
        ref_xy = track(frames)
        ref_truth = [(f[1]['object_u'], f[1]['object_v']) for f in frames]
        s_star = np.array([*ref_xy[0], calib.depth(*ref_xy)])
        q = q0.copy()
        q[:3] += [45e-6, -50e-6, 40e-6]
        rig.move_to(q)
        law = StereoPbvs(rig.nominal, calib, lam * 33.0)
        t0, reached = rig.clock.now(), math.nan
        px = frames[0][3]
        for _ in range(int((3.0 if lam == 0.1 else 5.0) * 33)):
            frames = both()
            xy = track(frames)
            cmd = law.command(Measurement(np.zeros(2), np.zeros(2), rig.q(), px,
                                          cameras_xy=(xy[0], xy[1]), target_3d=s_star))
            rig.robot.set_velocity(clamp(cmd.qdot, VMAX))
            e = _stereo_truth_error(frames, ref_truth, px)
            if math.isnan(reached) and np.all(np.abs(e) < 1e-6):
                reached = rig.clock.now() - t0
        rig.robot.set_velocity(np.zeros(6))
        rig.wait(0.1)
        e = _stereo_truth_error(both(), ref_truth, px)
        print(f'| {lam} | {calib.residual[0] * 1e6:.3f}, {calib.residual[1] * 1e6:.3f} | '
              f'{e[0] * 1e6:+.2f} | {e[1] * 1e6:+.2f} | {e[2] * 1e6:+.2f} | {reached:.2f} |')


def _stereo_truth_error(frames, ref_truth, px):
    """Truth error in camera 1's frame: x, y from camera 1, depth (camera 1 z = world z)
    from camera 2's image x (camera 2 looks along world +x; its image x is world −z...)."""
    (u1, v1), (u2, _) = ref_truth
    t1, t2 = frames[0][1], frames[1][1]
    return np.array([(t1['object_u'] - u1) * px, (t1['object_v'] - v1) * px,
                     -(t2['object_u'] - u2) * frames[1][3]])


# -- centring ------------------------------------------------------------------------------------

def _centring_rig(magnification: float, seed: int = 5, radius: float = 60.0):
    cfg = _yaml(ROOT / 'config' / 'sem_camera_node.yaml')
    rig = Rig(seed)
    cam = camera(cfg, rig.clock, rig.tcp, magnification=magnification)
    img, tr, _, _ = grab(cam, 256, 256)
    tracker = HomographyTracker(img, (127.5, 127.5), radius)
    R = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])   # rpy (0, −π/2, 0)
    law = HomographyCentering(rig.nominal, R, 5.0, 1.0)
    return rig, cam, tracker, law, np.array([tr['object_u'], tr['object_v']])


def _centre_step(rig, cam, tracker, law, extra=None):
    img, tr, t, px = grab(cam, 256, 256)
    res = tracker.update(img)
    if not res.ok:
        rig.robot.set_velocity(np.zeros(6))
        return None, tr, t, px, res.reason
    cmd = law.command(Measurement(np.asarray(res.centre), CENTRE_256, rig.q(), px))
    v = clamp(cmd.qdot, VMAX)
    if extra is not None:
        v = v + extra
    rig.robot.set_velocity(v)
    return res, tr, t, px, ''


def section_centring(quick, calibrated: Path | None = None):
    print('\n## Centring by homography on the SEM (sphere, 256², gain 5 /s, use_depth off, '
          'truth): re-centring after a 20 µm jump; centring while the rotation stage turns 75°')
    rig, cam, tracker, law, ref = _centring_rig(4000.0)
    q = rig.q()
    q[0] += 20e-6
    rig.move_to(q)
    t0, within, reason = rig.clock.now(), None, ''
    for _ in range(400):
        res, tr, t, px, reason = _centre_step(rig, cam, tracker, law)
        if res is None:
            break
        e = np.hypot(tr['object_u'] - ref[0], tr['object_v'] - ref[1])
        if e <= 1.0 and within is None:
            within = t - t0
        elif e > 1.0:
            within = None
        if within is not None and t - t0 - within > 0.5:
            break
    print(f'- ×4000, 20 µm jump ({20e-6 / px:.0f} px): back within 1 px of the reference in '
          + (f'{within:.2f} s' if within is not None else f'— not reached ({reason})'))
    # The rotation stage turns 75° (−37.5° → +37.5°); the TCP, ~6 mm from its axis, sweeps
    # millimetres. The stages follow by feed-forward through a kinematic model plus the image
    # feedback: the nominal model, a point-link calibration of the robot, and the true model
    # (what a perfect calibration gives).
    seconds = 30.0 if quick else 60.0
    if calibrated is None:
        data = synthetic_dataset(rig.true, 50, seed=7, xy_noise=0.2e-6, z_noise=0.5e-6)
        calibrated = PointLinkSolver(rig.nominal).solve(data, folds=0).model
        source = ('point-link calibration of 50 synthetic records (0.2 µm image-plane, 0.5 µm '
                  'depth noise, as the experiment\'s records)')
    else:
        calibrated, source = KinematicModel.load(calibrated), str(calibrated)
    print(f'- the calibrated model: {source}; its open-loop error over 40 orientations '
          f'{open_loop_error(calibrated, rig.true) * 1e6:.2f} µm (nominal '
          f'{open_loop_error(rig.nominal, rig.true) * 1e6:.1f} µm)')
    for label, model in (('nominal model', rig.nominal), ('calibrated model', calibrated),
                         ('true model', rig.true)):
        rig, cam, tracker, law, ref = _centring_rig(ROT_MAG)
        law.model = model
        q = rig.q()
        p0 = rig.true.tcp_position(q)
        q[5] = math.radians(-37.5)
        rig.move_to(rig.true.inverse_position(p0, q), timeout=30.0)
        img, tr, _, _ = grab(cam, 256, 256)
        tracker = HomographyTracker(img, (127.5, 127.5), ROT_RADIUS)
        ref = np.array([tr['object_u'], tr['object_v']])
        omega = math.radians(75.0) / seconds
        errs, lost, t0 = [], '', rig.clock.now()
        while rig.q()[5] < math.radians(37.5):
            img, tr, t, px = grab(cam, 256, 256)
            res = tracker.update(img)
            if not res.ok:
                dz = tr['object_depth'] - tr['lens_wd']
                dof = 4 * px * tr['lens_wd'] / cam.s.aperture
                lost = (f'; lost at {math.degrees(rig.q()[5]):+.1f}°: {res.reason}, the sphere '
                        f'then {dz * 1e6:+.1f} µm ({dz / dof:+.1f} DOF) from focus and '
                        f'{np.hypot(tr["object_u"] - ref[0], tr["object_v"] - ref[1]):.1f} px '
                        'from the reference (no depth axis here)')
                break
            qm, qd = rig.robot.read()
            cmd = law.command(Measurement(np.asarray(res.centre), CENTRE_256, qm, px, qdot=qd))
            v = clamp(cmd.qdot, VMAX)
            v[5] = omega
            rig.robot.set_velocity(v)
            if t - t0 > 1.0:
                errs.append(np.hypot(tr['object_u'] - ref[0], tr['object_v'] - ref[1]))
        rig.robot.set_velocity(np.zeros(6))
        errs = np.array(errs) if errs else np.array([math.nan])
        print(f'- ×{ROT_MAG:.0f} ({px * 1e6:.2f} µm/px), 75° at {math.degrees(omega):.2f}°/s, '
              f'feed-forward by the {label}: {len(errs)} frames, truth error mean '
              f'{np.nanmean(errs):.2f} px, max {np.nanmax(errs):.2f} px, '
              f'{np.mean(errs <= 1.0) * 100:.0f} % of frames within 1 px; '
              f'{tracker.redetections} feature re-detections{lost}')


# -- compute -------------------------------------------------------------------------------------

def section_compute(quick):
    print('\n## Compute, one core (KLT + RANSAC homography, 100 features)')
    cfg = _yaml(ROOT / 'config' / 'sem_camera_node.yaml')
    rig = Rig(7)
    cam = camera(cfg, rig.clock, rig.tcp, magnification=4000.0)
    frames = []
    rig.robot.set_velocity(np.array([20e-6, 10e-6, 0, 0, 0, 0]))
    for _ in range(31):
        frames.append(grab(cam, 512, 512)[0])
    tracker = HomographyTracker(frames[0], (255.5, 255.5), 200.0, max_features=100)
    times = []
    for f in frames[1:]:
        c0 = time.perf_counter()
        res = tracker.update(f)
        times.append(time.perf_counter() - c0)
        assert res.ok, res.reason
    copy_t = []
    for f in frames[1:]:
        c0 = time.perf_counter()
        _ = f.astype(np.float32).mean()
        copy_t.append(time.perf_counter() - c0)
    law = HomographyCentering(rig.nominal, np.eye(3), 1.0, 1.0)
    c0 = time.perf_counter()
    for _ in range(200):
        law.command(Measurement(np.array([250.0, 260.0]), np.array([255.5, 255.5]), np.zeros(6),
                                1e-7, depth_error=1e-6))
    law_t = (time.perf_counter() - c0) / 200
    med = float(np.median(times))
    print(f'- KLT + RANSAC per frame, 512², {len(tracker.ref_pts)} features: median '
          f'{med * 1e3:.2f} ms, max {max(times) * 1e3:.2f} ms (target ≤ 10 ms); '
          f'{med / np.median(copy_t):.0f}× one float conversion + mean of the frame '
          f'({np.median(copy_t) * 1e3:.3f} ms)')
    print(f'- control law (kinematic model + solve): {law_t * 1e3:.3f} ms; image-to-command '
          f'in the node ≈ {(med + law_t) * 1e3:.2f} ms + message conversion')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--quick', action='store_true', help='shorter runs')
    ap.add_argument('--calibrated', type=Path, default=None,
                    help='centring: the calibrated model to feed forward (e.g. an experiment\'s '
                         'robot_calibrated.yaml); default: a point-link solve of synthetic '
                         'records')
    ap.add_argument('--only', nargs='*', default=None,
                    choices=['calibration', 'micropositioning', 'tracking', 'pbvs',
                             'centring', 'compute'])
    a = ap.parse_args(argv)
    want = set(a.only or ['calibration', 'micropositioning', 'tracking', 'pbvs', 'centring',
                          'compute'])
    base = _yaml(ROOT / 'config' / 'optical' / 'ibvs_camera.yaml')
    cfgs = {'1×': base, '4×': {**base, 'magnification': 6.39}}
    t0 = time.perf_counter()
    cams = None
    if want & {'calibration', 'micropositioning', 'tracking'}:
        cams = section_calibration(cfgs, a.quick)
    if 'micropositioning' in want:
        section_micropositioning(cfgs, cams, a.quick)
    if 'tracking' in want:
        section_tracking(cfgs, cams, a.quick)
    if 'pbvs' in want:
        section_pbvs(a.quick)
    if 'centring' in want:
        section_centring(a.quick, a.calibrated)
    if 'compute' in want:
        section_compute(a.quick)
    print(f'\n(total {time.perf_counter() - t0:.0f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
