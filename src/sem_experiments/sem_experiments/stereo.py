"""The ``stereo`` experiment: two-camera position-based visual servoing (the stereo paper),
calibration then positioning in 3-D, on two simulated optical microscopes and the robot.

Starts ``robot_driver_node``, two ``sem_camera_node`` in ``/cam1`` and ``/cam2``
(``config/optical/stereo_cam{1,2}.yaml``, 320×240) and ``visual_servo_node`` in
``pbvs_stereo``, and the recorder. The servo calibrates the pair (``/visual_servo/calibrate``:
a walk of the stages seen by both cameras), the stages return home and the reference is taken;
the stages then move the object by ``--move`` (m, three stages) and the servo brings it back:
time to within 1 px in both cameras and the final errors from each camera's
``/sim/sem_truth``. Output: bag, ``summary.json``, ``report/experiment.md``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from sem_experiments import ExperimentFailed
from sem_experiments.ibvs import ok, uv
from sem_experiments.run_report import header_seconds, write_experiment_report
from sem_experiments.steps import (
    Progress,
    ramp_joints,
    servo_ready,
    start_recorder,
    stop_recorder,
    wait_state,
)
from sem_ros.graph import Graph

PX = 2.2e-6                       # the stereo cameras' pixel size [m]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--move', type=float, nargs=3, default=[45e-6, -50e-6, 40e-6],
                        help='displacement of the three stages before servoing [m]')


def run(args, out: Path, say) -> dict:
    t_start = time.monotonic()
    stereo_file = out / 'stereo.yaml'
    with Graph(out / 'logs') as graph:
        trs = [graph.probe.subscribe(f'/cam{c}/sim/sem_truth', JointState) for c in (1, 2)]
        joints = graph.probe.subscribe('/joint_states', JointState)
        status = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
        graph.start_node('robot_driver_node')
        for c in (1, 2):
            graph.start_node('sem_camera_node', '--params-file',
                             str(graph.root / 'config' / 'optical' / f'stereo_cam{c}.yaml'),
                             '-r', f'__ns:=/cam{c}', '-p', 'width:=320', '-p', 'height:=240',
                             name=f'cam{c}')
        graph.start_node('visual_servo_node', '-p', 'mode:=pbvs_stereo',
                         '-p', f'stereo_file:={stereo_file}', '-p', 'feature_radius:=70.0',
                         '-p', 'stereo_points:=16', '-p', 'stereo_range:=60e-6',
                         '-p', 'stereo_starts:=5', '-p', 'gain:=1.5',
                         '-p', 'max_features:=150', '-p', 'min_inliers:=8',
                         # the optical cameras run in wall time at 33 Hz: with the default 2
                         # periods, frames 61 ms late are stale, and a loaded machine's servo
                         # sent zero for lack of a fresh one (1.37 px off at the end)
                         '-p', 'stale_periods:=4.0')
        servo_ready(trs, status)
        rec = start_recorder(graph, out / 'bag', [
            '/cam1/sem/image', '/cam2/sem/image', '/cam1/sim/sem_truth', '/cam2/sim/sem_truth',
            '/joint_states', '/visual_servo/error', '/visual_servo/status'], sim_time=False)
        say(ok(graph, '/visual_servo/set_reference'))
        n0 = len(status)
        say(ok(graph, '/visual_servo/calibrate'))
        t_cal = time.monotonic()
        done = wait_state(status, lambda m: m.message == 'calibrated' or
                          m.message.startswith('failed'), 300, 'stereo calibration', n0,
                          Progress(say, 'stereo calibration', 'calibration',
                                   unit='set-points'))
        if done.message != 'calibrated':
            raise ExperimentFailed(f'stereo calibration: {done.message}')
        from visual_servo_node.camera_calibration import StereoCalibration
        calib = StereoCalibration.load(stereo_file)
        residual = [float(r) for r in calib.residual]
        say(f'stereo calibration in {time.monotonic() - t_cal:.0f} s: residuals '
            f'{residual[0] * 1e6:.3f}, {residual[1] * 1e6:.3f} µm')
        ramp_joints(graph, joints, np.zeros(6))
        refs = [uv(tr.last) for tr in trs]
        say(ok(graph, '/visual_servo/set_reference'))
        q = np.zeros(6)
        q[:3] = args.move
        ramp_joints(graph, joints, q, steps=10)
        time.sleep(1.0)
        offs = [float(np.hypot(*(uv(tr.last) - r))) for tr, r in zip(trs, refs, strict=True)]
        n_on = [len(tr) for tr in trs]
        say(ok(graph, '/visual_servo/enable', SetBool, True) +
            f' (camera 1 {offs[0]:.1f} px, camera 2 {offs[1]:.1f} px off)')
        settled = None
        t_end = time.monotonic() + 90
        while time.monotonic() < t_end and settled is None:
            ok_both, t_in = True, []
            for tr, r, n in zip(trs, refs, n_on, strict=True):
                msgs = tr.messages[n:]
                e = [np.hypot(*(uv(m) - r)) for m in msgs]
                if len(e) < 10 or max(e[-10:]) > 1.0:
                    ok_both = False
                    break
                t_in.append(header_seconds(msgs[-10]) - header_seconds(msgs[0]))
            if ok_both:
                settled = max(t_in)
            time.sleep(0.2)
        if settled is None:
            raise ExperimentFailed('pbvs: not within 1 px in both cameras in 90 s')
        time.sleep(2.0)
        finals = [float(np.hypot(*(uv(tr.last) - r))) for tr, r in zip(trs, refs, strict=True)]
        say(f'pbvs: within 1 px in both cameras after {settled:.2f} s; final {finals[0]:.3f} '
            f'and {finals[1]:.3f} px ({max(finals) * PX * 1e6:.2f} µm)')
        stop_recorder(rec, 'stereo')
    summary = {'calibration_residual_m': residual, 'move_m': list(args.move),
               'offset_px': offs, 'settle_s': settled, 'final_error_px': finals,
               'wall_s': round(time.monotonic() - t_start, 1), 'bag': str(out / 'bag')}
    report = write_experiment_report(out, 'Stereo PBVS experiment', [
        '| | camera 1 | camera 2 |',
        '|---|---|---|',
        f'| calibration residual | {residual[0] * 1e6:.3f} µm | {residual[1] * 1e6:.3f} µm |',
        f'| offset before servoing | {offs[0]:.1f} px | {offs[1]:.1f} px |',
        f'| final error | {finals[0]:.3f} px | {finals[1]:.3f} px |', '',
        f'Within 1 px in both cameras {settled:.2f} s after the servo was enabled.', ''])
    summary['report'] = str(report)
    return summary
