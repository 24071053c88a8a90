"""sem_camera_node over ROS: frame timing in ROS time, state pairing, refusals, start-up errors."""

from __future__ import annotations

import math
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Log
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64, Float64MultiArray, Int32
from std_srvs.srv import Trigger

from sem_core.image import bin_down, image_to_array
from sem_core.transforms import Pose, rpy_matrix
from sem_ros.conversions import stamp_ns

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
NODE = '/sem_camera_node'


def stamps(inbox) -> list[int]:
    return [stamp_ns(m.header.stamp) for m in inbox.messages]


def state_of(msg: JointState) -> dict[str, float]:
    return dict(zip(msg.name, msg.position, strict=True))


def median_period(inbox, since: int = 0) -> float:
    t = np.array(stamps(inbox)[since:]) * 1e-9
    return float(np.median(np.diff(t)))


def check_period(image, status, since: int, expected: float, label: str) -> None:
    """The frames' stamps are spaced by the scan time: never less, and no more unless the
    camera could not keep up: its render alone took 3/4 of the scan or more (wall time), on a
    machine loaded by other work (a fresh clone's run beside a busy loop: 54.8 ms for 16.9)."""
    got = median_period(image, since=since)
    render = [float(dict((kv.key, kv.value) for kv in m.values).get('render_ms', 'nan'))
              for m in status.messages[-10:]]
    render_s = float(np.nanmedian(render)) * 1e-3 if render else math.nan
    print(f'{label}: period {got * 1e3:.3f} ms, expected {expected * 1e3:.3f} ms, render '
          f'{render_s * 1e3:.2f} ms')
    assert got > 0.95 * expected, (got, expected)            # never faster than the scan
    if render_s < 0.75 * expected:
        assert got < 1.05 * expected, (got, expected, render_s)
    else:
        print(f'{label}: the render took {render_s / expected:.2f} of the scan: a machine '
              'too busy to keep its pace; only the lower bound is checked')


def test_frame_period_in_ros_time(graph):
    from diagnostic_msgs.msg import DiagnosticStatus
    image = graph.probe.subscribe('/sem/image', Image)
    state = graph.probe.subscribe('/sem/state', JointState)
    status = graph.probe.subscribe('/sem/status', DiagnosticStatus, latched=True)
    graph.start_node('sem_camera_node', '-p', 'width:=256', '-p', 'height:=256',
                     '-p', 'dwell_time:=1.8e-7')
    image.wait_count(15, timeout=60)
    check_period(image, status, 2, 256 * (256 * 180e-9 + 20e-6), '180 ns')

    result = graph.probe.set_parameters(NODE, dwell_time=720e-9)
    assert result[0].successful, result[0].reason
    first = state.wait(lambda m: state_of(m)['dwell_time'] == pytest.approx(720e-9),
                       timeout=20, what='a frame at 720 ns')
    start = stamps(image).index(stamp_ns(first.header.stamp))
    image.wait_count(start + 12, timeout=60)
    check_period(image, status, start, 256 * (256 * 720e-9 + 20e-6), '720 ns')


def test_frames_follow_simulated_time(graph):
    """With use_sim_time and /clock at 2× real time, periods hold in ROS time."""
    clock = graph.probe.subscribe('/clock', Clock)
    image = graph.probe.subscribe('/sem/image', Image)
    graph.processes.start('clock', [str(ROOT / '.venv/bin/sem_clock'), '--ros-args',
                                    '-p', 'real_time_factor:=2.0'])
    clock.wait(timeout=30, what='/clock')
    graph.start_node('sem_camera_node', '-p', 'use_sim_time:=true', '-p', 'width:=128',
                     '-p', 'height:=128', '-p', 'dwell_time:=4e-6')
    image.wait_count(3, timeout=60)
    t_wall = time.monotonic()
    n0 = len(image)
    image.wait_count(n0 + 10, timeout=60)
    wall = time.monotonic() - t_wall
    expected = 128 * (128 * 4e-6 + 20e-6)
    got = median_period(image, since=n0)
    print(f'sim time: period {got * 1e3:.2f} ms (expected {expected * 1e3:.2f}), '
          f'{wall / (len(image) - n0) * 1e3:.2f} ms of wall time per frame')
    assert abs(got / expected - 1) < 0.05
    # ROS time ran faster than the wall's (a camera timed by the wall clock: ratio 1); not a
    # speed target (0.6 × the period per frame failed once, 43.8 ms against 40.9 on a loaded
    # fresh clone: ratio 1.56 at factor 2)
    assert got * (len(image) - n0) / wall > 1.2


def test_states_pair_with_images_and_bad_input_changes_nothing(graph):
    image = graph.probe.subscribe('/sem/image', Image)
    state = graph.probe.subscribe('/sem/state', JointState)
    rosout = graph.probe.subscribe('/rosout', Log)
    proc = graph.start_node('sem_camera_node', '-p', 'width:=128', '-p', 'height:=128')
    image.wait_count(5, timeout=60)
    wd_pub = graph.probe.publisher('/sem/working_distance_cmd', Float64)
    step_pub = graph.probe.publisher('/sem/focus_step_cmd', Int32)
    graph.probe.wait_for_subscriber('/sem/working_distance_cmd')

    bad_wds = [math.nan, math.inf, -math.inf, 1e-3, 0.2, -9.6e-3]
    for k, wd in enumerate(bad_wds):
        n = len(rosout)
        wd_pub.publish(Float64(data=wd))
        line = rosout.wait(lambda m: 'refused working distance' in m.msg, since=n, timeout=10,
                           what=f'refusal of {wd}')
        assert repr(wd) in line.msg and '0.003' in line.msg and '0.05' in line.msg, line.msg
        assert line.level == Log.ERROR
        assert k == len(bad_wds) - 1 or proc.running()
    for step in (-5, 4001):
        n = len(rosout)
        step_pub.publish(Int32(data=step))
        rosout.wait(lambda m, s=step: f'refused focus step {s}' in m.msg, since=n, timeout=10)
    stig_pub = graph.probe.publisher('/sem/stigmator_cmd', Float64MultiArray)
    graph.probe.wait_for_subscriber('/sem/stigmator_cmd')
    for values, words in (([math.nan, 0.0], 'stigmator_x nan'),
                          ([0.0, math.inf], 'stigmator_y inf'),
                          ([6e-5, 0.0], 'stigmator_x 6e-05'), ([1e-6], '1 values, expected 2'),
                          ([0.0, 0.0, 0.0], '3 values, expected 2')):
        n = len(rosout)
        stig_pub.publish(Float64MultiArray(data=values))
        line = rosout.wait(lambda m: 'refused stigmator' in m.msg, since=n, timeout=10,
                           what=f'refusal of {values}')
        assert words in line.msg and line.level == Log.ERROR, line.msg
    n = len(state)
    state.wait_count(n + 3, timeout=30)
    assert all(state_of(m)['working_distance'] == 9.6e-3 for m in state.messages)
    assert all(state_of(m)['stigmator_x'] == 0.0 == state_of(m)['stigmator_y']
               for m in state.messages)
    stig_pub.publish(Float64MultiArray(data=[2e-6, -3e-6]))
    state.wait(lambda m: (state_of(m)['stigmator_x'], state_of(m)['stigmator_y'])
               == (2e-6, -3e-6), timeout=20)

    bad = graph.probe.set_parameters(NODE, magnification=-5.0)
    assert not bad[0].successful
    for name, value in (('wd_min', 0.0), ('wd_min', 0.06), ('wd_max', 0.09)):
        bad = graph.probe.set_parameters(NODE, **{name: value})    # safety limits: fixed
        assert not bad[0].successful, (name, value)
    n = len(rosout)
    wd_pub.publish(Float64(data=1e-6))                 # still below the floor of 3 mm
    rosout.wait(lambda m: 'refused working distance 1e-06' in m.msg, since=n, timeout=10)
    assert graph.probe.call('/sem/degauss', Trigger).success

    wd_pub.publish(Float64(data=9.65e-3))
    moved = state.wait(lambda m: state_of(m)['working_distance'] == 9.65e-3, timeout=20)
    step_pub.publish(Int32(data=1300))
    state.wait(lambda m: state_of(m)['focus_step'] == 1300.0, timeout=20)
    assert proc.running()

    # Every image has its state, with the very same stamp, and in order.
    image_stamps, state_stamps = stamps(image), stamps(state)
    common = set(image_stamps) & set(state_stamps)
    assert len(common) >= len(image_stamps) - 2
    assert image_stamps == sorted(image_stamps)
    assert stamp_ns(moved.header.stamp) in set(image_stamps)
    assert state_of(moved)['magnification'] == 8300.0


@pytest.mark.parametrize('args,words', [
    (('-p', 'scene:=nowhere'), ['nowhere', 'sphere', 'steps', 'grid']),
    (('-p', 'backend:=tescan'), ['tescan', 'sim', 'fibsem']),
    (('-p', 'scene:=inclined', '-p', 'scene_args:=tilt=3'), ['tilt', 'inclination']),
])
def test_bad_start_parameters_fail_with_the_valid_choices(graph, args, words):
    proc = graph.start_node('sem_camera_node', *args)
    assert proc.wait(30) == 2, proc.log_text()
    log = proc.log_text()
    assert 'Traceback' not in log
    for w in words:
        assert w in log, log


def test_held_object_follows_tcp_pose_topic(graph):
    """The grid target, turned by a pose on /sim/tcp_pose, is where /sim/sem_truth says."""
    image = graph.probe.subscribe('/sem/image', Image)
    truth = graph.probe.subscribe('/sim/sem_truth', JointState)
    graph.start_node('sem_camera_node', '-p', 'scene:=grid', '-p', 'magnification:=4850.0',
                     '-p', 'noise:=false', '-p', 'scan_jitter:=0.0', '-p', 'drift_rate:=0.0',
                     '-p', 'stage_drift:=0.0',
                     '-p', 'robot_base_pose:=[0.0,0.0,0.0,0.0,0.0,0.0]')
    image.wait_count(2, timeout=60)
    home = Pose.from_xyz_rpy([0.0, 0.0, 9.6e-3], [0.0, -math.pi / 2, math.pi])
    pose = Pose(rpy_matrix(0.2, -0.25, 0.3) @ home.R, home.p + np.array([6e-6, -4e-6, 2e-6]))
    q = pose.quat()
    pub = graph.probe.publisher('/sim/tcp_pose', PoseStamped)
    msg = PoseStamped()
    msg.header.frame_id = 'robot_base'
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, pose.p)
    (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
     msg.pose.orientation.w) = map(float, q)
    t_end = time.monotonic() + 20
    found = None
    while time.monotonic() < t_end and found is None:
        msg.header.stamp = graph.probe.node.get_clock().now().to_msg()
        pub.publish(msg)
        time.sleep(0.02)
        for t in truth.messages[-3:]:
            s = state_of(t)
            if abs(s['object_u'] - (255.5 + 6e-6 / 1.16796e-7)) < 1.0:
                found = t
    assert found is not None, 'the object never moved to the published pose'
    s = state_of(found)
    img = next(m for m in image.messages if m.header.stamp == found.header.stamp)
    arr = image_to_array(img).astype(float)
    u, v = s['object_u'], s['object_v']
    gold = arr[round(v) - 1:round(v) + 2, round(u) - 1:round(u) + 2].mean()
    bright = (arr > 0.5 * (np.median(arr) + gold)).astype(np.uint8)
    _, labels, _, cents = cv2.connectedComponentsWithStats(bright)
    k = labels[round(v), round(u)]
    assert k > 0
    err = math.hypot(cents[k][0] - u, cents[k][1] - v)
    print(f'centre dot at {cents[k]}, truth ({u:.2f}, {v:.2f}): {err:.3f} px')
    assert err <= 0.5


def test_the_preview_is_the_frame_binned_after_a_delay_at_its_rate(graph):
    """``sem/preview``: the viewers' copy of a frame, binned by a whole factor to
    ``preview_max_side``, with the frame's own stamp, written ``preview_delay`` after the
    frame, at most ``preview_rate`` a second; no such topic with ``preview_rate`` 0."""
    image = graph.probe.subscribe('/sem/image', Image)
    state = graph.probe.subscribe('/sem/state', JointState)
    preview = graph.probe.subscribe('/sem/preview', Image)
    graph.start_node('sem_camera_node', '-p', 'width:=512', '-p', 'height:=384',
                     '-p', 'dwell_time:=1e-7', '-p', 'preview_max_side:=200',
                     '-p', 'preview_rate:=5.0', '-p', 'preview_delay:=0.05')
    preview.wait_count(6, timeout=60)
    image.wait_count(len(image) + 2, timeout=30)
    last = max(stamps(preview))            # the probe's inboxes are read apart: its state too
    state.wait(lambda m: stamp_ns(m.header.stamp) >= last, timeout=10, what='the states')
    frames = {stamp_ns(m.header.stamp): m for m in image.messages}
    states = dict(zip(stamps(state), state.source_ns, strict=True))
    for msg, written in zip(preview.messages, preview.source_ns, strict=True):
        t = stamp_ns(msg.header.stamp)
        assert (msg.width, msg.height, msg.encoding) == (170, 128, 'mono8')   # 512 / 3
        assert t in states, 'a preview without the state of its stamp'
        assert (written - states[t]) * 1e-9 >= 0.045
        if t in frames:
            want = bin_down(image_to_array(frames[t]), 3)
            assert np.array_equal(image_to_array(msg), want)
    gaps = np.diff(np.array(preview.source_ns, dtype=float)) * 1e-9
    print(f'preview: {len(preview)} messages, gaps {np.round(gaps, 3)} s')
    assert gaps.min() >= 0.8 / 5.0            # offered 0.9 / rate apart, written a little later
    assert sum(stamp_ns(m.header.stamp) in frames for m in preview.messages) >= 4

    other = graph.probe.subscribe('/cam2/sem/state', JointState)
    graph.start_node('sem_camera_node', '-r', '__ns:=/cam2', '-p', 'width:=64',
                     '-p', 'height:=64', '-p', 'preview_rate:=0.0', name='cam2')
    other.wait_count(2, timeout=60)
    assert graph.probe.node.count_publishers('/cam2/sem/preview') == 0
    assert graph.probe.node.count_publishers('/cam2/sem/image') == 1


def test_working_distances_between_two_frames_are_applied_in_their_order(graph):
    """A lower WD and then the target, sent back to back (as the autofocus approaches a WD
    from below): the lens crosses both, so it focuses on the lower side of its play (the
    simulator's truth, `lens_wd`); had only the newest been applied, moving down from above
    would leave it on the upper side. The frame's state shows the target."""
    truth = graph.probe.subscribe('/sim/sem_truth', JointState)
    state = graph.probe.subscribe('/sem/state', JointState)
    graph.start_node('sem_camera_node', '-p', 'width:=64', '-p', 'height:=64',
                     '-p', 'hysteresis:=5e-6')
    state.wait_count(3, timeout=60)
    wd_pub = graph.probe.publisher('/sem/working_distance_cmd', Float64)
    graph.probe.wait_for_subscriber('/sem/working_distance_cmd')
    target = 9.6e-3
    results = []
    for via in ([], [target - 20e-6]):
        wd_pub.publish(Float64(data=target + 100e-6))              # from above, first
        truth.wait(lambda m: state_of(m)['lens_wd'] > target + 90e-6, since=len(truth),
                   timeout=30, what='the lens above')
        for wd in (*via, target):
            wd_pub.publish(Float64(data=wd))
        n = len(state)
        st = state.wait(lambda m: state_of(m)['working_distance'] == target, since=n,
                        timeout=30, what='a frame at the target')
        same = truth.wait(lambda m, st=st: m.header.stamp == st.header.stamp, since=0,
                          timeout=10, what='the truth of that frame')
        results.append(state_of(same)['lens_wd'] - target)
    print(f'lens − target: directly {results[0] * 1e6:+.2f} µm, by way of 20 µm below '
          f'{results[1] * 1e6:+.2f} µm')
    assert abs(results[0] - 2.5e-6) < 1e-9 and abs(results[1] + 2.5e-6) < 1e-9, results
