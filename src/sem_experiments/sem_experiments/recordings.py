"""The ``recordings`` experiment: the small recordings the replay tests play back.

``scripts/make_recordings.sh`` runs it into ``tests/data/replay/``. Three short runs of the
simulated graph, each recorded by the project's recorder (``scripts/record.sh``, in ROS time,
only the topics a replay test needs):

- ``focus_sweep``: the sphere at ×4000 in 128² frames, the working distance stepped from
  2 DOF below to 2 DOF above its best focus by DOF/6 (``/sem/image``, ``/sem/state``,
  ``/sim/sem_truth``);
- ``tracking``: the sphere at ×4000 in 128² frames, held still for 4 s, then moved by the
  stages around a square of 10 px and back (``/sem/image``, ``/sem/state``,
  ``/sim/sem_truth``, ``/joint_states``);
- ``acquisition``: a point-link acquisition of 16 configurations on the calibration graph,
  then its solve (``/calibration/configuration``, ``/calibration/status``; the data set and
  the solved model next to the bag).
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Duration
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from sem_core.optics import depth_of_field_of_pixel
from sem_experiments import ExperimentFailed, write_summary
from sem_experiments import calibration as cal
from sem_experiments.run_report import named
from sem_experiments.steps import number, start_recorder, stop_recorder, wait_state
from sem_ros.graph import Graph, Inbox, WaitTimeout

RUNS = ('focus_sweep', 'tracking', 'acquisition')
SIM_TIME = ('-p', 'use_sim_time:=true')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--only', choices=RUNS, nargs='+', default=list(RUNS),
                        help='make only these recordings')
    parser.add_argument('--configurations', type=int, default=16,
                        help='configurations of the acquisition recording (default 16)')


def camera(graph: Graph, *params: str) -> None:
    graph.start_node('sem_camera_node', *SIM_TIME, '-p', 'scene:=sphere', '-p', 'width:=128',
                     '-p', 'height:=128', '-p', 'dwell_time:=3e-5', *params)


def wait_frames(inbox: Inbox, n: int, what: str) -> None:
    try:
        inbox.wait_count(len(inbox) + n, timeout=60)
    except WaitTimeout as exc:
        raise ExperimentFailed(f'{what}: no frames ({exc})') from None


def focus_sweep(out: Path, say) -> dict:
    with Graph(out / 'logs') as graph:
        state = graph.probe.subscribe('/sem/state', JointState)
        truth = graph.probe.subscribe('/sim/sem_truth', JointState)
        graph.start_node('sem_clock', '-p', 'real_time_factor:=2.0')
        camera(graph, '-p', 'magnification:=4000.0')
        wait_frames(truth, 2, 'focus sweep')
        best = named(truth.last, 'best_focus_wd')
        s = state.last
        dof = depth_of_field_of_pixel(named(s, 'pixel_size'), best, named(s, 'aperture'))
        pub = graph.probe.publisher('/sem/working_distance_cmd', Float64)
        graph.probe.wait_for_subscriber('/sem/working_distance_cmd', timeout=30)
        rec = start_recorder(graph, out / 'bag', ['/sem/image', '/sem/state', '/sim/sem_truth'],
                             name='recorder_focus_sweep')
        wds = best + dof * np.arange(-12, 13) / 6
        say(f'focus sweep: {len(wds)} frames over ±2 DOF ({dof * 1e6:.1f} µm) around '
            f'{best * 1e3:.4f} mm')
        for wd in wds:
            n0 = len(state)
            pub.publish(Float64(data=float(wd)))
            try:     # the frame scanned at it (the one after the command is applied)
                state.wait(lambda m, wd=wd: abs(named(m, 'working_distance') - wd) < 1e-9,
                           since=n0, timeout=30, what=f'a frame at WD {wd * 1e3:.4f} mm')
            except WaitTimeout as exc:
                raise ExperimentFailed(f'focus sweep: {exc}') from None
        wait_frames(state, 1, 'focus sweep')
        stop_recorder(rec, 'focus sweep')
    return {'frames': len(wds), 'dof_m': dof, 'best_focus_wd_m': best}


def tracking(out: Path, say) -> dict:
    with Graph(out / 'logs') as graph:
        truth = graph.probe.subscribe('/sim/sem_truth', JointState)
        joints = graph.probe.subscribe('/joint_states', JointState)
        graph.start_node('sem_clock', '-p', 'real_time_factor:=2.0')
        graph.start_node('robot_driver_node', *SIM_TIME, '-p', 'publish_rate:=20.0')
        camera(graph, '-p', 'magnification:=4000.0')
        wait_frames(truth, 2, 'tracking')
        joints.wait(timeout=30, what='joint states')
        px = 0.29 / (4000 * 128)                    # pixel size [m] at ×4000, 128 px
        a = 10 * px
        graph.probe.publisher('/joint_trajectory_controller/joint_trajectory', JointTrajectory)
        graph.probe.wait_for_subscriber('/joint_trajectory_controller/joint_trajectory', 30)
        rec = start_recorder(graph, out / 'bag', ['/sem/image', '/sem/state', '/sim/sem_truth',
                                                  '/joint_states'], name='recorder_tracking')
        n0 = len(truth)
        wait_frames(truth, 8, 'tracking')          # 4 s still: the reference
        traj = JointTrajectory(joint_names=list(joints.last.name))   # the driver's names
        path = [(0, 0), (a, 0), (a, a), (0, a), (0, 0)]
        for k, (x, y) in enumerate(path):
            pt = JointTrajectoryPoint(positions=[x, y, 0.0, 0.0, 0.0, 0.0])
            pt.time_from_start = Duration(sec=4 * k)
            traj.points.append(pt)
        say(f'tracking: a square of 10 px ({a * 1e6:.2f} µm) in 16 s')
        graph.probe.publish('/joint_trajectory_controller/joint_trajectory', traj)
        wait_frames(truth, 36, 'tracking')         # 16 s of motion, 2 s still
        stop_recorder(rec, 'tracking')
        frames = len(truth) - n0
    return {'frames': frames, 'square_m': a}


def acquisition(out: Path, say, n: int) -> dict:
    t0 = time.monotonic()
    with Graph(out / 'logs') as graph:
        st = cal.start_graph(graph, out, n, 4.0, extra={'calibration_node':
                                                          ['-p', "bag_dir:=''"]})
        for node, inbox in st.items():
            inbox.wait(timeout=60, what=f'status of {node}')
        rec = start_recorder(graph, out / 'bag', ['/calibration/configuration',
                                                  '/calibration/status'],
                             name='recorder_acquisition', settle=0.0)
        wait_state(st['sem_camera_node'], lambda m: number(m, 'frames') >= 5, 120,
                       'five SEM frames', 0)
        cal.global_focus(graph, st, say)
        got = cal.acquire(graph, st, say)
        got.update(cal.solve(graph, st, say))
        stop_recorder(rec, 'acquisition')
    shutil.rmtree(out / 'report', ignore_errors=True)      # the replay test solves again
    got['wall_s'] = round(time.monotonic() - t0, 1)
    return got


def run(args, out: Path, say) -> dict:
    summary: dict = {}
    for name in args.only:
        t0 = time.monotonic()
        say(f'recording {name}')
        sub = out / name
        sub.mkdir(parents=True, exist_ok=True)
        if name == 'focus_sweep':
            summary[name] = focus_sweep(sub, say)
        elif name == 'tracking':
            summary[name] = tracking(sub, say)
        else:
            summary[name] = acquisition(sub, say, args.configurations)
        shutil.rmtree(sub / 'logs', ignore_errors=True)
        size = sum(f.stat().st_size for f in (sub / 'bag').iterdir())
        summary[name]['bag_bytes'] = size
        write_summary(sub, summary[name])     # with its recording (--only keeps the others)
        say(f'{name}: {size / 1e6:.2f} MB in {time.monotonic() - t0:.0f} s')
    return summary

