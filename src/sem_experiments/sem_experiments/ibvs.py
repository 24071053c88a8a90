"""The ``ibvs`` experiment: micropositioning and tracking by image-based visual servoing (the
IBVS paper's two protocols) on the simulated optical microscope and robot, over ROS.

Starts ``robot_driver_node``, ``sem_camera_node`` (the optical microscope of
``config/optical/ibvs_camera.yaml``: the 400 µm textured micro-cube, 320×240) and
``visual_servo_node`` in ``ibvs_uncalibrated`` from a Jacobian 40 % too small and rotated by
30° (RLS corrects it while servoing), and the recorder. Micropositioning: the reference is
taken, the stages move the cube by ``--offset`` px (a ramp of 1 px set-points), the servo is
enabled; the time to within 1 px and the final error come from ``/sim/sem_truth``. Tracking:
``target_trajectory`` moves the target around a circle of ``--circle`` px diameter in
``--period`` s; the tracking error over the second lap. Output: bag, ``summary.json``,
``report/experiment.md`` with the error over time.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from sem_experiments import ExperimentFailed
from sem_experiments.run_report import header_seconds, report_dir, write_experiment_report
from sem_experiments.steps import (
    call,
    ramp_joints,
    servo_ready,
    start_recorder,
    stop_recorder,
)
from sem_ros.graph import Graph, WaitTimeout

PX = 9.9e-6 / 1.59                  # optical pixel size at the paper's 1× [m]
W, H = 320, 240


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--offset', type=float, default=30.0, help='positioning offset [px]')
    parser.add_argument('--circle', type=float, default=40.0,
                        help='tracking: diameter of the target circle [px]')
    parser.add_argument('--period', type=float, default=20.0, help='tracking: one lap [s]')


def uv(msg: JointState) -> np.ndarray:
    t = dict(zip(msg.name, msg.position, strict=True))
    return np.array([t['object_u'], t['object_v']])


def ok(graph, name: str, srv=Trigger, data: bool | None = None, patience: float = 10.0) -> str:
    """A service call that must succeed; a refusal for stale frames or for a camera's first
    frame not come yet (set_reference before the servo has a frame of a camera just
    started; with two cameras a pair comes a little later) is retried for ``patience`` s."""
    return call(graph, name, retry_on=('stale', 'no frame yet'), patience=patience, srv=srv,
                data=data)


def run(args, out: Path, say) -> dict:
    t_start = time.monotonic()
    a = math.radians(30.0)
    J0 = 0.6 / PX * np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    with Graph(out / 'logs') as graph:
        root = graph.root
        tr = graph.probe.subscribe('/sim/sem_truth', JointState)
        joints = graph.probe.subscribe('/joint_states', JointState)
        status = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
        graph.start_node('robot_driver_node')
        graph.start_node('sem_camera_node', '--params-file',
                         str(root / 'config' / 'optical' / 'ibvs_camera.yaml'),
                         '-p', f'width:={W}', '-p', f'height:={H}')
        graph.start_node('visual_servo_node', '-p', 'mode:=ibvs_uncalibrated',
                         '-p', f'initial_jacobian:={[float(v) for v in J0.ravel()]}',
                         '-p', 'feature_radius:=30.0')
        servo_ready([tr], status)
        rec = start_recorder(graph, out / 'bag', [
            '/sem/image', '/sem/state', '/sim/sem_truth', '/joint_states', '/visual_servo/error',
            '/visual_servo/status', '/visual_servo/target', '/velocity_controller/commands'],
            sim_time=False)
        ref = uv(tr.last)
        say(ok(graph, '/visual_servo/set_reference'))
        # micropositioning: the cube moved by the offset along image x, then the servo on
        q = np.array(joints.last.position)
        q[0] += args.offset * PX
        ramp_joints(graph, joints, q, steps=int(round(args.offset)))   # 1 px per set-point
        try:
            tr.wait(lambda m: np.hypot(*(uv(m) - ref)) > args.offset - 1, since=len(tr) - 1,
                    timeout=20, what='the cube offset')
        except WaitTimeout as exc:
            raise ExperimentFailed(str(exc)) from None
        time.sleep(1.0)
        off = float(np.hypot(*(uv(tr.last) - ref)))
        n_on = len(tr)
        say(ok(graph, '/visual_servo/enable', SetBool, True) + f' ({off:.1f} px off)')
        t_end = time.monotonic() + 60
        settled = None
        while time.monotonic() < t_end:
            msgs = tr.messages[n_on:]
            errs = [np.hypot(*(uv(m) - ref)) for m in msgs]
            if len(errs) >= 10 and max(errs[-10:]) <= 1.0:
                settled = header_seconds(msgs[-10]) - header_seconds(msgs[0])
                break
            time.sleep(0.2)
        if settled is None:
            raise ExperimentFailed('micropositioning: not within 1 px in 60 s')
        time.sleep(2.0)
        final = float(np.hypot(*(uv(tr.last) - ref)))
        say(f'micropositioning: {off:.1f} px → within 1 px after {settled:.2f} s, final '
            f'{final:.3f} px ({final * PX * 1e6:.3f} µm)')
        # tracking: a moving target around the reference
        targets = graph.probe.subscribe('/visual_servo/target', PointStamped)
        n_track = len(tr)
        t_track = time.monotonic()
        graph.start_node('target_trajectory', '-p', 'shape:=circle',
                         '-p', f'centre:=[{float(ref[0])!r}, {float(ref[1])!r}]',
                         '-p', f'size:={args.circle}', '-p', f'period:={args.period}')
        while time.monotonic() - t_track < 2 * args.period + 3:
            time.sleep(0.5)
        say(f'tracking: {len(targets)} targets, {len(tr) - n_track} frames')
        ok(graph, '/visual_servo/enable', SetBool, False)
        stop_recorder(rec, 'ibvs')
        track = tracking_error(tr.messages[n_track:], targets.messages, args.period)
    say(f'tracking a {args.circle:g} px circle in {args.period:g} s: error r.m.s. '
        f'{track["rms_px"]:.2f} px, max {track["max_px"]:.2f} px over the second lap')
    summary = {'offset_px': off, 'settle_s': settled, 'final_error_px': final,
               'final_error_m': final * PX,
               'tracking': {k: v for k, v in track.items() if k != 'series'},
               'wall_s': round(time.monotonic() - t_start, 1), 'bag': str(out / 'bag')}
    summary['report'] = str(write_report(out, summary, track['series']))
    return summary


def tracking_error(truth_msgs, target_msgs, period: float) -> dict:
    """Distance of the true object from the target it was given, over the second lap."""
    if not truth_msgs or not target_msgs:
        raise ExperimentFailed('tracking: no frames or no targets')
    tt = np.array([header_seconds(m) for m in target_msgs])
    tp = np.array([[m.point.x, m.point.y] for m in target_msgs])
    t0 = tt[0] + period                          # the first lap is the pull-in
    rows = []
    for m in truth_msgs:
        t = header_seconds(m)
        if t < t0 or t > tt[-1]:
            continue
        k = int(np.searchsorted(tt, t, side='right')) - 1     # the target in force at t
        rows.append((t - tt[0], float(np.hypot(*(uv(m) - tp[max(k, 0)])))))
    if not rows:
        raise ExperimentFailed('tracking: no frame in the second lap')
    e = np.array([r[1] for r in rows])
    return {'frames': len(rows), 'rms_px': float(np.sqrt(np.mean(e ** 2))),
            'max_px': float(e.max()), 'series': rows}


def write_report(out: Path, s: dict, rows: list) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    rep = report_dir(out)
    series = np.array(rows)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(series[:, 0], series[:, 1], lw=0.8)
    ax.set_xlabel('time since the first target [s]')
    ax.set_ylabel('object − target [px]')
    ax.set_title('IBVS tracking of a moving target (second lap)')
    fig.tight_layout()
    fig.savefig(rep / 'tracking.png', dpi=110)
    plt.close(fig)
    t = s['tracking']
    lines = ['| | measured |', '|---|---|',
             f'| micropositioning offset | {s["offset_px"]:.1f} px |',
             f'| time to within 1 px | {s["settle_s"]:.2f} s |',
             f'| final error | {s["final_error_px"]:.3f} px ({s["final_error_m"] * 1e6:.3f} µm) |',
             f'| tracking error r.m.s. / max (second lap) | {t["rms_px"]:.2f} / '
             f'{t["max_px"]:.2f} px over {t["frames"]} frames |', '',
             '![tracking error](tracking.png)', '']
    return write_experiment_report(out, 'IBVS experiment', lines)
