"""Recorded experiments as tests: recordings of tests/data/replay/ played by scripts/replay.sh
(with /clock) into one node at a time, without any simulator running.

The recordings are made by scripts/make_recordings.sh (the ``recordings`` experiment); the
truth each test compares with (``/sim/sem_truth``, the solved model) was recorded with them.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from helpers.servers import Page, url_in_log
from std_srvs.srv import Trigger

from autofocus_node.laws import Sample, parabola_peak
from calibration_node.point_link import open_loop_error
from sem_core.bag import BagReader, deserialize
from sem_core.kinematics import KinematicModel
from sem_core.optics import depth_of_field_of_pixel
from sem_experiments.steps import values

pytestmark = pytest.mark.graph          # the player and the node under test are processes
ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / 'tests' / 'data' / 'replay'
SIM_TIME = ('-p', 'use_sim_time:=true')


def recorded(name: str, topic: str) -> list:
    """(stamp s, message) of one topic of a recording, from the bag itself."""
    with BagReader(DATA / name / 'bag') as bag:
        out = []
        for m in bag.messages([topic]):
            msg = deserialize(m.data, m.msgtype)
            out.append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, msg))
    return out


def named(msg, key: str) -> float:
    return float(msg.position[list(msg.name).index(key)])


def key(stamp) -> int:
    return stamp.sec * 10 ** 9 + stamp.nanosec



def replay(graph, name: str, *args: str):
    return graph.start_script('replay.sh', str(DATA / name / 'bag'), '--clock',
                              '--wait-for-subscribers', '20', *args, name=f'replay_{name}')


def wait_exit(proc, timeout: float) -> int:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if proc.returncode is not None:
            return proc.returncode
        time.sleep(0.1)
    raise AssertionError(f'{proc.name} still running after {timeout:.0f} s')


def test_autofocus_finds_the_recorded_best_focus(graph):
    """The focus sweep (25 frames, ±2 DOF) into the autofocus node: its sharpness of each
    frame (in an ROI on the sphere), peaked by the laws' parabola, is within DOF/4 of the
    simulator's recorded best focus."""
    truth = recorded('focus_sweep', '/sim/sem_truth')
    states = recorded('focus_sweep', '/sem/state')
    best = float(np.mean([named(m, 'best_focus_wd') for _, m in truth]))
    s0 = states[0][1]
    dof = depth_of_field_of_pixel(named(s0, 'pixel_size'), best, named(s0, 'aperture'))
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    graph.start_node('autofocus_node', *SIM_TIME, '-p', 'roi:=[24, 24, 80, 80]')
    status.wait(timeout=30, what='autofocus status')
    n0 = len(status)
    # the topics the node takes (the player waits for a subscriber on every topic it plays;
    # the truth is read from the bag above)
    assert wait_exit(replay(graph, 'focus_sweep', '--rate', '10', '--topics', '/sem/image',
                            '/sem/state'), 90) == 0
    time.sleep(0.5)
    seen = {}
    for m in status.messages[n0:]:
        v = values(m)
        wd, s = float(v['working_distance']), float(v['sharpness'])
        if np.isfinite(s):
            seen[round(wd, 10)] = s               # one frame per WD of the sweep
    assert len(seen) >= 20, f'{len(seen)} frames evaluated of {len(states)}'
    samples = [Sample(wd, s) for wd, s in sorted(seen.items())]
    k = int(np.argmax([x.s for x in samples]))
    assert 0 < k < len(samples) - 1, 'the sharpness peak is at the end of the sweep'
    peak = parabola_peak(samples, k)
    print(f'{len(samples)} frames: peak at {peak * 1e3:.5f} mm, recorded best focus '
          f'{best * 1e3:.5f} mm: {(peak - best) * 1e6:+.2f} µm (DOF/4 = {dof / 4 * 1e6:.1f} µm)')
    assert abs(peak - best) <= dof / 4


def test_tracker_follows_the_recorded_truth(graph):
    """The tracking recording (the sphere still, then a 10 px square) into the visual servo:
    its object positions move with the recorded truth within 0.5 px. The lab page watches:
    a bag has no ``/sem/preview`` (nor a camera offering it), so it reads the recorded
    ``/sem/image`` itself, its frames as recorded with their column state and the tracked
    object drawn."""
    truth = {key(m.header.stamp): np.array([named(m, 'object_u'), named(m, 'object_v')])
             for _, m in recorded('tracking', '/sim/sem_truth')}
    recorded_wd = [named(m, 'working_distance') for _, m in recorded('tracking', '/sem/state')]
    obj = graph.probe.subscribe('/visual_servo/object', PointStamped)
    status = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
    # 128² frames of the 10 µm sphere hold 8 corners (256² ones 14): 6 inliers suffice here
    graph.start_node('visual_servo_node', *SIM_TIME, '-p', 'mode:=center_homography',
                     '-p', 'use_depth:=false', '-p', 'feature_radius:=30.0',
                     '-p', 'min_inliers:=6')
    dash = graph.start_node('sem_dashboard', '-p', 'port:=0')
    page = Page(url_in_log(dash, 'the lab page: ').replace('http://', 'ws://') + 'ws')
    status.wait(timeout=30, what='visual servo status')
    try:
        _track_the_recording(graph, truth, obj)
        frames = [m for m in page.texts if m['type'] == 'frame']
        print(f'the page: {len(frames)} replayed frames of {len(recorded_wd)} recorded')
        assert 'showing /sem/image' in dash.log_text()
        assert '/sem/preview' not in dash.log_text()
        assert len(frames) >= 10
        assert all(m['factor'] == 1.0 and m['width'] == 128 for m in frames)  # as recorded
        assert all(any(abs(m['state']['working_distance'] - w) < 1e-12 for w in recorded_wd)
                   for m in frames)
        assert any(m['object'] is not None for m in frames), 'no tracked object drawn'
        assert page.wait(lambda m: m['type'] == 'status'
                         and m['topic'] == '/visual_servo/status', 5, 'the servo status')
    finally:
        page.close()


def _track_the_recording(graph, truth, obj) -> None:
    player = replay(graph, 'tracking', '--rate', '2', '--topics', '/sem/image', '/sem/state',
                    '/joint_states')
    # the reference on a frame of the first 4 s, while the object is still
    t_end = time.monotonic() + 30
    while True:
        res = graph.probe.call('/visual_servo/set_reference', Trigger, timeout=10)
        if res.success or time.monotonic() > t_end:
            break
        time.sleep(0.2)
    assert res.success, res.message
    assert wait_exit(player, 120) == 0
    time.sleep(0.5)
    assert len(obj) >= 30, f'only {len(obj)} tracked frames'
    first = obj.messages[0]
    t_ref = key(first.header.stamp)
    centre = np.array([first.point.x, first.point.y])
    err, moved = [], 0.0
    for m in obj.messages:
        t = key(m.header.stamp)
        if t not in truth:
            continue
        d_obj = np.array([m.point.x, m.point.y]) - centre
        d_true = truth[t] - truth[t_ref]
        err.append(np.hypot(*(d_obj - d_true)))
        moved = max(moved, np.hypot(*d_true))
    err = np.array(err)
    print(f'{len(err)} tracked frames, truth moved up to {moved:.1f} px: tracking error '
          f'r.m.s. {np.sqrt(np.mean(err ** 2)):.3f} px, max {err.max():.3f} px')
    assert moved > 9.0, 'the recording does not move the object'
    assert err.max() <= 0.5


def test_calibration_reproduces_the_recorded_model(graph, tmp_path):
    """The acquisition recording's configurations (calibration/configuration) into a
    calibration node collecting them: its solve gives the recorded model."""
    configs = recorded('acquisition', '/calibration/configuration')
    status = graph.probe.subscribe('/calibration/status', DiagnosticStatus, latched=True)
    graph.start_node('calibration_node', *SIM_TIME, '-p', 'acquire_from:=topic',
                     '-p', f'n_configurations:={len(configs)}',
                     '-p', f'dataset_file:={tmp_path / "point_link.csv"}',
                     '-p', f'model_file:={tmp_path / "model.yaml"}',
                     '-p', f'report_dir:={tmp_path / "report"}')
    status.wait(timeout=30, what='calibration status')
    res = graph.probe.call('/calibration/acquire', Trigger)
    assert res.success, res.message
    # the recorded acquisition took minutes of ROS time: played 200 times as fast
    # (only the configurations: the recorded /calibration/status would mix with the node's)
    assert wait_exit(replay(graph, 'acquisition', '--rate', '200', '--topics',
                            '/calibration/configuration'), 120) == 0
    done = status.wait(lambda m: m.message.startswith(('acquired', 'failed')), timeout=30,
                       what='the collection to end')
    assert done.message.startswith('acquired'), done.message
    assert values(done)['configurations_done'] == str(len(configs))
    res = graph.probe.call('/calibration/solve', Trigger)
    assert res.success, res.message
    solved = status.wait(lambda m: m.message in ('solved',) or m.message.startswith('failed'),
                         timeout=60, what='the solve')
    assert solved.message == 'solved', solved.message
    got = KinematicModel.load(tmp_path / 'model.yaml')
    want = KinematicModel.load(DATA / 'acquisition' / 'robot_calibrated.yaml')
    # The same model is the same motion: the recorded model's TCP, driven by the stages of
    # the new one's inverse kinematics about the object, stays put. Parameters need not match
    # one by one: 16 configurations leave near-equivalent columns (j3.beta, j6.beta) whose
    # pivoting order a rounding difference flips, another but equivalent parameterisation.
    same = open_loop_error(got, want)
    diff = np.abs(got.parameter_vector() - want.parameter_vector())
    print(f'{len(configs)} configurations replayed; open loop of the recorded model through '
          f'the new one {same:.2e} m; largest parameter difference {diff.max():.2e} (m or rad)')
    assert same < 1e-9
    made = json.loads((DATA / 'acquisition' / 'summary.json').read_text())
    assert float(values(solved)['rms_residual']) == pytest.approx(made['rms_residual_m'],
                                                                  rel=1e-6)
