"""visual_servo_node over ROS, closed on sem_camera_node and robot_driver_node.

The node sees only images, their state and the joints; the tests read the simulator's truth
(/sim/sem_truth: the true image position of the TCP) to judge it.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from sem_experiments.steps import call as steps_call
from sem_experiments.steps import ramp_joints, values
from sem_interfaces.action import CameraCalibration

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
OPTICAL_IBVS = str(ROOT / 'config' / 'optical' / 'ibvs_camera.yaml')



def truth(msg: JointState) -> dict[str, float]:
    return dict(zip(msg.name, msg.position, strict=True))


def uv(msg: JointState) -> np.ndarray:
    t = truth(msg)
    return np.array([t['object_u'], t['object_v']])


def call(graph, name, srv=Trigger, data=None, retry_on='', patience=30.0):
    """Call a service that must succeed (``steps.call``); a refusal containing ``retry_on``
    (not ready yet) is retried for ``patience`` seconds. set_reference is also retried while
    the servo's last frame is stale (its subscription meets a camera started seconds ago later
    than the probe's: the node still had the previous camera's last frame, and a reference on
    it was lost at once)."""
    waits = tuple(w for w in (retry_on, 'stale' if name.endswith('set_reference') else '') if w)
    return steps_call(graph, name, retry_on=waits, patience=patience, srv=srv, data=data)


def wait_frames(tr, status, n=3):
    """Until the servo node itself has frames and joint states."""
    tr.wait_count(n, timeout=60)
    status.wait(lambda m: int(values(m)['frames']) >= n and values(m)['joints'] == 'True',
                timeout=60, what='frames and joints at the servo')


def wait_tcp_poses(graph, node='/sem_camera_node'):
    """Until camera ``node`` (its fully qualified name) draws the robot-held object at
    /sim/tcp_pose: until then it draws it at the scene's own pose (discovery takes ~1.5 s,
    more under load). Frames from before misled the affine calibration (6.98 against 6.23 µm
    per px, a fresh-clone suite) and the reference of the cube's IBVS."""
    ns = node.rsplit('/', 1)[0]
    status = graph.probe.subscribe(f'{ns}/sem/status', DiagnosticStatus, latched=True)
    status.wait(lambda m: m.name == node and int(values(m).get('tcp_poses', '0')) > 0,
                timeout=60, what=f'{node} taking /sim/tcp_pose')
    # The status counts the poses taken when the frame is published; that frame, and the one
    # rendered beside it, can still be drawn without them, and a loaded servo works a few
    # frames behind. A CI run's reference of the cube came from such a frame: the servo
    # converged (0.004 px by its own error) with the cube 1.44 px off (truth), the 0.044-rad
    # tilt of the true robot's TCP over the 200 µm from the top face to the TCP. So wait
    # until the servo has taken ten frames more.
    servo = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
    first = servo.wait(lambda m: 'frames' in values(m), timeout=60, what='the servo status')
    n0 = int(values(first)['frames'])
    servo.wait(lambda m: int(values(m).get('frames', '0')) >= n0 + 10, timeout=60,
               what='ten frames more at the servo')


def settle(truth_inbox, ref_uv, status, timeout=60.0, tol=1.0, frames=5):
    """Wait until the truth stays within tol px of ref_uv for `frames` frames."""
    try:
        return _settle(truth_inbox, ref_uv, timeout, tol, frames)
    except AssertionError:
        tail = [round(float(np.hypot(*(uv(m) - ref_uv))), 2) for m in truth_inbox.messages[-30:]]
        raise AssertionError(f'not within {tol} px; last errors {tail}; status '
                             f'{status.last.message} {values(status.last)}') from None


def _settle(truth_inbox, ref_uv, timeout, tol, frames):
    return truth_inbox.wait(lambda m: np.hypot(*(uv(m) - ref_uv)) <= tol
                            and all(np.hypot(*(uv(x) - ref_uv)) <= tol
                                    for x in truth_inbox.messages[-frames:]),
                            since=len(truth_inbox) - 1, timeout=timeout,
                            what=f'object within {tol} px of {ref_uv}')


def sem_centring(graph, *servo_args):
    """Robot, SEM (sphere, ×4000, 256²) and centring without depth; (truth, joints, status)."""
    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    joints = graph.probe.subscribe('/joint_states', JointState)
    status = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
    graph.start_node('robot_driver_node')
    graph.start_node('sem_camera_node', '-p', 'scene:=sphere', '-p', 'width:=256',
                     '-p', 'height:=256', '-p', 'magnification:=4000.0')
    graph.start_node('visual_servo_node', '-p', 'mode:=center_homography',
                     '-p', 'use_depth:=false', '-p', 'feature_radius:=60.0', *servo_args)
    wait_frames(tr, status)
    wait_tcp_poses(graph)
    return tr, joints, status


def test_center_homography_recentres_from_30_px(graph):
    tr, joints, status = sem_centring(graph)
    ref = uv(tr.last)
    call(graph, '/visual_servo/set_reference')
    px = 0.29 / (4000 * 256)                          # pixel size at ×4000, 256 px
    q = np.zeros(6)
    q[0] = 34 * px                                     # j1 moves the object along image x
    ramp_joints(graph, joints, q, duration=1.0)
    tr.wait(lambda m: np.hypot(*(uv(m) - ref)) > 29, since=len(tr) - 1, timeout=10,
            what='the object 30 px off')
    off = uv(tr.last) - ref
    assert np.hypot(*off) > 29, off
    call(graph, '/visual_servo/enable', SetBool, True)
    settle(tr, ref, status)
    final = np.hypot(*(uv(tr.last) - ref))
    print(f'center_homography: {np.hypot(*off):.1f} px -> {final:.2f} px')
    status.wait(lambda m: m.message == 'converged', since=len(status) - 1, timeout=20)



def test_a_lost_depth_input_is_said_while_centring_goes_on(graph):
    """Centring with its depth axis driven by the autofocus tracking; then the autofocus
    node is killed. The servo must say that its depth input is gone (status value
    `depth_input`, level warn, no depth error shown as 0) while it keeps centring in the
    image plane."""
    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    status = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
    depth = graph.probe.subscribe('/autofocus/depth', Range)
    graph.start_node('robot_driver_node')
    graph.start_node('sem_camera_node', '-p', 'scene:=sphere', '-p', 'width:=256',
                     '-p', 'height:=256', '-p', 'magnification:=4000.0')
    autofocus = graph.start_node('autofocus_node')
    servo = graph.start_node('visual_servo_node', '-p', 'mode:=center_homography',
                             '-p', 'feature_radius:=60.0', *LOADED)
    wait_frames(tr, status)
    wait_tcp_poses(graph)
    call(graph, '/autofocus/track', SetBool, True)
    depth.wait_count(3, timeout=60)
    call(graph, '/visual_servo/enable', SetBool, True)
    driven = None
    for _ in range(5):         # a reference needs a depth within depth_timeout of its frame:
        call(graph, '/visual_servo/set_reference')    # on a loaded machine, take it again
        try:
            driven = status.wait(lambda m: values(m).get('depth_input') == 'driven',
                                 timeout=6, since=len(status) - 1, what='the depth driven')
            break
        except AssertionError:
            continue
    assert driven is not None, values(status.last)
    assert values(driven)['error_z'] != 'nan'
    autofocus.signal(signal.SIGKILL)
    t0 = time.monotonic()
    lost = status.wait(lambda m: values(m).get('depth_input', '').startswith('lost'),
                       since=len(status) - 1, timeout=10, what='the depth input said lost')
    print(f'{time.monotonic() - t0:.2f} s after the kill: {values(lost)["depth_input"]}')
    assert lost.level == DiagnosticStatus.WARN
    assert values(lost)['error_z'] == 'nan'
    time.sleep(1.0)
    assert values(status.last)['depth_input'].startswith('lost')     # said on every frame
    assert servo.running()
    assert status.last.message in ('servoing', 'converged'), status.last.message


def test_centring_puts_the_true_object_where_it_is_sent(graph):
    """The shipped graph (sphere at ×8300, 512²; autofocus and servo as configured): targets
    away from the reference, relative to the servo's own tracked point, must move the sphere
    itself (simulator truth) by as much; the node's own error is not the judge. A tracker
    whose features also lay on the static background, or drifted through chained
    re-detections, stopped 8.6 and 14.8 px from where (+30, −20) px sent it."""
    from sem_ros.conversions import stamp_ns

    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    obj = graph.probe.subscribe('/visual_servo/object', PointStamped)
    status = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
    graph.probe.publisher('/visual_servo/target', PointStamped)
    graph.start_node('robot_driver_node')
    graph.start_node('sem_camera_node')
    graph.start_node('autofocus_node')
    graph.start_node('visual_servo_node', *LOADED)
    wait_frames(tr, status)
    wait_tcp_poses(graph)
    said = call(graph, '/visual_servo/set_reference')
    assert 'segmented (' in said, said
    obj.wait_count(len(obj) + 5, timeout=20)
    by = {stamp_ns(m.header.stamp): uv(m) for m in tr.messages[-40:]}
    pairs = [(by[stamp_ns(o.header.stamp)], np.array([o.point.x, o.point.y]))
             for o in obj.messages[-5:] if stamp_ns(o.header.stamp) in by]
    assert pairs, 'no tracked frame matched by stamp'
    offset = np.mean([t - o for t, o in pairs], axis=0)      # truth − tracked
    ref = pairs[-1][1]
    call(graph, '/visual_servo/enable', SetBool, True)
    for rel in ((30.0, -20.0), (-45.0, 25.0)):
        target = ref + rel
        msg = PointStamped()
        msg.point.x, msg.point.y = (float(v) for v in target)
        msg.header.stamp = graph.probe.node.get_clock().now().to_msg()
        graph.probe.publish('/visual_servo/target', msg)
        settle(tr, target + offset, status, timeout=30, tol=0.5)
        err = np.hypot(*(uv(tr.last) - target - offset))
        print(f'target {rel} px from the reference: the sphere {err:.3f} px from it (truth); '
              f'the node says {values(status.last)["error_px"]} px')
        assert err <= 0.5

GRID_ARGS = 'scene_args:=pitch=300e-6;diameter=150e-6;extent=3e-3;resolution=5e-6;' \
            'texture=2e-3;z=0.05;floor=0.055'
PX_1X = 9.9e-6 / 1.59                                 # optical pixel size at the paper's 1×
# The cameras run in wall time (optical ones at 33 Hz): frames more than two periods late are
# stale by default. Loaded CI runs ended with the object 1.37 px from the reference, the servo
# sending zero for lack of a fresh frame, and (SEM frames 0.08 s old against 0.074 s) with
# the lost-object test never commanding: four periods, as the calibration experiment allows.
# Frames 1 s old stay refused (the stale-frames test).
LOADED = ('-p', 'stale_periods:=4.0')


def optical_camera(graph, *extra, name='sem_camera_node'):
    return graph.start_node('sem_camera_node', '--params-file', OPTICAL_IBVS, '-p',
                            'width:=320', '-p', 'height:=240', *extra, name=name)


def offset_and_servo(graph, tr, joints, status, label, dq=(30 * PX_1X, 0.0)):
    wait_frames(tr, status)
    ref = uv(tr.last)
    call(graph, '/visual_servo/set_reference')
    q = np.zeros(6)
    q[:2] = dq
    # a smooth trajectory, 10 px/s (0.3 px per optical frame): set-point steps of 1 px every
    # 0.1 s, each crossed in a few ms, lost the cube of the affine IBVS test in 4 of 10 runs
    # of an idle machine (double edges in the frames); the trajectory in 2 of 13
    ramp_joints(graph, joints, q, duration=3.0)
    tr.wait(lambda m: np.hypot(*(uv(m) - ref)) > 29, since=len(tr) - 1, timeout=10,
            what='the object 30 px off')
    tr.wait_count(len(tr) + 3, timeout=10)
    off = np.hypot(*(uv(tr.last) - ref))
    call(graph, '/visual_servo/enable', SetBool, True)
    settle(tr, ref, status)
    final = np.hypot(*(uv(tr.last) - ref))
    print(f'{label}: {off:.1f} px -> {final:.2f} px (truth; the node says '
          f'{values(status.last)["error_px"]} px, keyframes {values(status.last)["keyframes"]}, '
          f'on the reference {values(status.last)["on_reference"]})')
    status.wait(lambda m: m.message == 'converged', since=len(status) - 1, timeout=20)


def test_affine_calibration_then_calibrated_ibvs(graph, tmp_path):
    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    joints = graph.probe.subscribe('/joint_states', JointState)
    status = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
    cam_file = tmp_path / 'camera.yaml'
    graph.start_node('robot_driver_node')
    grid = optical_camera(graph, '-p', 'scene:=grid', '-p', GRID_ARGS,
                          '-p', 'working_distance:=0.05', name='grid_camera')
    graph.start_node('visual_servo_node', '-p', 'mode:=ibvs_calibrated',
                     '-p', f'camera_file:={cam_file}', '-p', 'calibration_grid:=4',
                     '-p', 'calibration_step:=20e-6', '-p', 'feature_radius:=30.0',
                     *LOADED)
    wait_frames(tr, status)
    wait_tcp_poses(graph)
    # the calibration as an action: a first goal cancelled after two set-points (the robot
    # goes back to where it started), then one to the end
    joints.wait(timeout=30, what='/joint_states at the probe')
    q0 = np.array(joints.last.position)
    run = graph.probe.send_goal('/visual_servo/calibrate', CameraCalibration)
    t_end = time.monotonic() + 60
    while not (run.feedback and run.feedback[-1].done >= 2):
        assert time.monotonic() < t_end, run.feedback[-1:]
        time.sleep(0.05)
    assert run.cancel().goals_canceling
    word, res = run.result(timeout=20)
    assert (word, res.outcome, res.file) == ('CANCELED', 'cancelled', ''), res
    joints.wait(lambda m: np.max(np.abs(np.array(m.position) - q0)[:3]) < 50e-9,
                since=len(joints) - 1, timeout=20, what='the stages back at the start')
    run = graph.probe.send_goal('/visual_servo/calibrate', CameraCalibration)
    word, res = run.result(timeout=120)
    assert (word, res.outcome, res.file) == ('SUCCEEDED', 'calibrated', str(cam_file)), res
    done = [f.done for f in run.feedback if f.phase == 'walking']
    assert done == sorted(done) and done[-1] >= run.feedback[0].total - 1 > 10, done
    assert res.pixel_size == pytest.approx(PX_1X, rel=0.01)
    from visual_servo_node.camera_calibration import AffineCamera
    cam = AffineCamera.load(cam_file)
    assert res.residual_px == pytest.approx(cam.residual_px)
    print(f'affine camera: {cam.pixel_size * 1e6:.4f} µm/px (truth {PX_1X * 1e6:.4f}), '
          f'residual {cam.residual_px:.3f} px, J = {cam.J.tolist()}')
    assert cam.pixel_size == pytest.approx(PX_1X, rel=0.01)
    assert cam.residual_px < 0.3
    grid.stop()
    optical_camera(graph, '-r', '__node:=cube_camera', name='cube_camera')
    wait_tcp_poses(graph, '/cube_camera')
    n0 = len(tr)
    tr.wait(lambda m: len(tr) >= n0 + 20 and np.ptp([uv(x) for x in tr.messages[-20:]],
                                                       axis=0).max() < 0.05,
            since=n0, timeout=90, what='the cube still in the new camera')
    offset_and_servo(graph, tr, joints, status, 'ibvs_calibrated')


def test_uncalibrated_ibvs_converges_from_a_wrong_jacobian(graph):
    """Initial Jacobian 40 % too small and rotated by 30°: RLS corrects it while servoing."""
    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    joints = graph.probe.subscribe('/joint_states', JointState)
    status = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
    a = np.radians(30.0)
    J0 = 0.6 / PX_1X * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    graph.start_node('robot_driver_node')
    optical_camera(graph)
    graph.start_node('visual_servo_node', '-p', 'mode:=ibvs_uncalibrated',
                     '-p', f'initial_jacobian:={[float(v) for v in J0.ravel()]}',
                     '-p', 'feature_radius:=30.0', *LOADED)
    tr.wait_count(40, timeout=60)
    wait_tcp_poses(graph)
    offset_and_servo(graph, tr, joints, status, 'ibvs_uncalibrated', dq=(20 * PX_1X,
                                                                         -23 * PX_1X))


# Stereo calibration then PBVS: the stereo experiment, run by tests/test_experiments.py and
# judged there by /sim/sem_truth (the same graph; its own test here ran it a second time).


def test_lost_object_stops_the_robot(graph, tmp_path):
    """A wrong camera-to-base rotation (yaw by π, in the robot model file) pushes the object
    away instead of back: it leaves the frame, the node reports lost, sends zero once and
    commands nothing more."""
    from sem_core.kinematics import KinematicModel
    wrong = KinematicModel.load(ROOT / 'config' / 'robot_nominal.yaml')
    wrong.base_camera_rpy = np.array([0.0, -np.pi / 2, np.pi])
    wrong.save(tmp_path / 'wrong_camera.yaml')
    cmds = graph.probe.subscribe('/velocity_controller/commands', Float64MultiArray)
    tr, joints, status = sem_centring(graph, '-p', 'gain:=5.0',
                                      '-p', f'model_file:={tmp_path / "wrong_camera.yaml"}',
                                      *LOADED)
    call(graph, '/visual_servo/set_reference')
    q = np.zeros(6)
    q[1] = 10 * 0.29 / (4000 * 256)     # 10 px along image y, an axis the wrong yaw reverses
    ramp_joints(graph, joints, q)       # (lost within 1 s; from noise alone it took 5-35 s)
    call(graph, '/visual_servo/enable', SetBool, True)
    lost = status.wait(lambda m: m.message == 'lost', since=len(status) - 1, timeout=60,
                       what='lost')
    assert np.hypot(*(uv(tr.last) - [127.5, 127.5])) > 40    # it did run away
    n = len(cmds)
    time.sleep(1.0)
    after = cmds.messages[n:]
    assert all(not any(m.data) for m in after), 'a command after lost was not zero'
    assert cmds.messages[n - 1].data.tolist() == [0.0] * 6 or not any(cmds.last.data)
    assert np.all(np.abs(joints.last.velocity[:3]) < 1e-7), joints.last.velocity
    # No reference any more: enabling again moves nothing.
    print(f'lost: {values(lost)}; {len(after)} commands in the second after, all zero')


def _texture(n=256, shift=(0.0, 0.0), seed=5):
    rng = np.random.default_rng(seed)
    base = rng.random((n // 8 + 2, n // 8 + 2))
    import cv2
    big = cv2.resize(base, (n * 2 + 16, n * 2 + 16), interpolation=cv2.INTER_CUBIC)
    M = np.float32([[1, 0, shift[0] - n // 2], [0, 1, shift[1] - n // 2]])
    img = cv2.warpAffine(big.astype(np.float32), M, (n, n))
    return np.clip(img * 200 + 20, 0, 255).astype(np.uint8)


class ProbeCamera:
    """The probe plays the SEM camera: ``send`` publishes a frame and its state, stamped
    ``age`` seconds ago (wall time: the node runs without use_sim_time)."""

    NAMES = ('working_distance', 'magnification', 'pixel_size', 'width', 'height')

    def __init__(self, graph):
        from sensor_msgs.msg import Image
        self.pub_img = graph.probe.publisher('/sem/image', Image)
        self.pub_state = graph.probe.publisher('/sem/state', JointState)
        graph.probe.wait_for_subscriber('/sem/image')
        graph.probe.wait_for_subscriber('/sem/state')

    def send(self, img, age=0.0, encoding='mono8', state_size=None) -> float:
        from sem_ros.conversions import image_msg, to_stamp
        ns = time.time_ns() - int(age * 1e9)
        stamp = to_stamp(ns)
        msg = image_msg(img, 'mono8', stamp, 'sem_image')
        msg.encoding = encoding
        w, h = state_size or (img.shape[1], img.shape[0])
        st = JointState(name=list(self.NAMES), position=[9.6e-3, 4000.0, 0.29 / (4000 * 256),
                                                   float(w), float(h)])
        st.header.stamp = stamp
        self.pub_img.publish(msg)
        self.pub_state.publish(st)
        time.sleep(0.05)
        return ns * 1e-9


def test_stale_frames_bad_frames_and_bad_targets_move_nothing(graph):
    """The probe plays the camera: a reference on frames stamped 2 s in the past is refused;
    frames stamped 1 s in the past, wrong encodings, sizes that disagree with the state, NaN
    and out-of-frame targets give no motion; the same frames stamped now do (so the test can
    fail)."""
    from rcl_interfaces.msg import Log
    rosout = graph.probe.subscribe('/rosout', Log)
    cmds = graph.probe.subscribe('/velocity_controller/commands', Float64MultiArray)
    graph.start_node('robot_driver_node')
    graph.start_node('visual_servo_node', '-p', 'mode:=center_homography',
                     '-p', 'use_depth:=false', '-p', 'feature_radius:=80.0')
    send = ProbeCamera(graph).send
    for _ in range(10):                       # 2 s old: no reference on them
        send(_texture(), age=2.0)
    res = graph.probe.call('/visual_servo/set_reference', Trigger, timeout=30)
    assert not res.success and 'stale' in res.message, res.message
    for _ in range(40):                       # fresh frames: a reference, once one is
        send(_texture())                      # taken within stale_periods of the last
        res = graph.probe.call('/visual_servo/set_reference', Trigger, timeout=30)
        if res.success:
            break
        assert 'stale' in res.message, res.message
    assert res.success, res.message
    call(graph, '/visual_servo/enable', SetBool, True)
    n = len(cmds)
    shifted = _texture(shift=(20.0, 0.0))
    time.sleep(1.2)                          # frames 1 s old, yet newer than the reference's
    for _ in range(10):
        send(shifted, age=1.0)                                   # stale
    for _ in range(5):
        send(shifted, encoding='rgb8')                           # wrong encoding
        send(shifted, state_size=(512, 512))                     # size mismatch
    for point in [(np.nan, 10.0), (1000.0, 10.0), (-5.0, 3.0)]:
        target = PointStamped()
        target.point.x, target.point.y = point
        graph.probe.publish('/visual_servo/target', target)
    time.sleep(0.3)
    moving = [m for m in cmds.messages[n:] if any(m.data)]
    assert not moving, f'{len(moving)} non-zero commands from refused input'
    said = ' | '.join(m.msg for m in rosout.messages if m.name == 'visual_servo_node')
    for words in ('old', "'rgb8'", '512×512', 'not finite', 'outside the'):
        assert words in said, f'no warning with {words!r}: {said}'
    for _ in range(40):                                          # fresh: it moves
        send(shifted)
        if any(any(m.data) for m in cmds.messages[n:]):
            break
    cmds.wait(lambda m: any(m.data), since=n, timeout=5, what='a command from fresh frames')


def test_a_frame_ahead_of_the_joint_states_waits_for_them(graph):
    """The probe plays the camera and the drive: a frame 0.6 s newer than the last
    joint_states commands nothing until joint_states of its time arrive, and then does, with
    no other frame (at a high real-time factor the drive's messages lag the camera's); one whose
    joint_states come after it went stale commands nothing."""
    from rcl_interfaces.msg import Log
    rosout = graph.probe.subscribe('/rosout', Log)
    cmds = graph.probe.subscribe('/velocity_controller/commands', Float64MultiArray)
    graph.start_node('visual_servo_node', '-p', 'mode:=center_homography',
                     '-p', 'use_depth:=false', '-p', 'feature_radius:=80.0',
                     '-p', 'stale_periods:=20.0')       # stale 1 s after a frame's end
    cam = ProbeCamera(graph)
    pub_joints = graph.probe.publisher('/joint_states', JointState)
    graph.probe.wait_for_subscriber('/joint_states')

    def joints(t: float) -> None:
        from sem_ros.conversions import to_stamp
        msg = JointState(name=[f'j{i}' for i in range(1, 7)], position=[0.0] * 6,
                         velocity=[0.0] * 6)
        msg.header.stamp = to_stamp(int(t * 1e9))
        pub_joints.publish(msg)

    for _ in range(10):
        joints(cam.send(_texture()))
    call(graph, '/visual_servo/set_reference')
    call(graph, '/visual_servo/enable', SetBool, True)
    shifted = _texture(shift=(20.0, 0.0))
    for wait, commanded in ((0.3, True), (1.6, False)):
        time.sleep(0.6)                    # the last joint_states 0.6 s behind the next frame
        n = len(cmds)
        t = cam.send(shifted)
        time.sleep(wait)
        moving = [m for m in cmds.messages[n:] if any(m.data)]
        assert not moving, f'{len(moving)} commands from a frame ahead of its joints'
        joints(t + 0.01)                   # now the joints reach the frame's time
        if commanded:
            cmds.wait(lambda m: any(m.data), since=n, timeout=5,
                      what='the waiting frame\'s command once its joints came')
            call(graph, '/visual_servo/enable', SetBool, False)
            for _ in range(3):             # a fresh start: no command left to keep alive
                joints(cam.send(_texture()))
            call(graph, '/visual_servo/set_reference')
            call(graph, '/visual_servo/enable', SetBool, True)
        else:
            time.sleep(0.5)
            moving = [m for m in cmds.messages[n:] if any(m.data)]
            assert not moving, f'{len(moving)} commands from a frame that went stale waiting'
    said = ' | '.join(m.msg for m in rosout.messages if m.name == 'visual_servo_node')
    assert 'when its joint_states came' in said, said


def test_target_trajectory_publishes_the_shape(graph):
    targets = graph.probe.subscribe('/visual_servo/target', PointStamped)
    graph.start_node('target_trajectory', '-p', 'shape:=circle', '-p', 'size:=60.0',
                     '-p', 'centre:=[100.0, 80.0]', '-p', 'period:=2.0', '-p', 'rate:=50.0')
    targets.wait_count(60, timeout=30)
    pts = np.array([[m.point.x, m.point.y] for m in targets.messages])
    r = np.hypot(pts[:, 0] - 100.0, pts[:, 1] - 80.0)
    np.testing.assert_allclose(r, 30.0, atol=1e-6)
    angles = np.unwrap(np.arctan2(pts[:, 1] - 80.0, pts[:, 0] - 100.0))
    assert np.ptp(angles) > np.pi                   # more than half a lap in > 1 s


def test_max_velocity_is_held_within_the_robots_own(graph):
    """The servo asks the driver for its max_velocity: one of ours above it is said at start
    (and commands are scaled into the robot's), and refused when set at run time."""
    from rcl_interfaces.msg import Log
    rosout = graph.probe.subscribe('/rosout', Log, latched=True)
    graph.start_node('robot_driver_node')
    graph.start_node('visual_servo_node', '-p', 'mode:=center_homography', '-p',
                     'max_velocity:=[2.0e-3, 0.5e-3, 0.5e-3, 0.0, 0.0, 0.0]')
    line = rosout.wait(lambda m: m.name == 'visual_servo_node' and 'robot' in m.msg
                       and 'max_velocity' in m.msg, timeout=30)
    assert "above the robot's own" in line.msg and 'j1 0.002 > 0.001' in line.msg, line.msg
    res = graph.probe.set_parameters('/visual_servo_node',
                                     max_velocity=[1.5e-3, 0.5e-3, 0.5e-3, 0.0, 0.0, 0.0])
    assert not res[0].successful and "above the robot's own limit" in res[0].reason
    res = graph.probe.set_parameters('/visual_servo_node',
                                     max_velocity=[0.8e-3, 0.5e-3, 0.5e-3, 0.0, 0.0, 0.0])
    assert res[0].successful, res[0].reason


def test_a_camera_killed_while_centring_stops_the_robot_and_the_servo_says_so(graph):
    """SIGKILL of the camera in the middle of a centring move: the servo sends zero once its
    last frame is stale, the true joints stop, and its status says why; the camera started
    again, the servo tracks its object again and ends the move."""
    from rcl_interfaces.msg import Log
    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    true_q = graph.probe.subscribe('/sim/joint_states', JointState)
    joints = graph.probe.subscribe('/joint_states', JointState)
    status = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
    rosout = graph.probe.subscribe('/rosout', Log)
    camera_args = ('-p', 'scene:=sphere', '-p', 'width:=256', '-p', 'height:=256',
                   '-p', 'magnification:=4000.0')
    graph.start_node('robot_driver_node')
    camera = graph.start_node('sem_camera_node', *camera_args)
    cmds = graph.probe.subscribe('/velocity_controller/commands', Float64MultiArray)
    servo = graph.start_node('visual_servo_node', '-p', 'mode:=center_homography',
                             '-p', 'use_depth:=false', '-p', 'feature_radius:=60.0',
                             '-p', 'max_velocity:=[0.05e-3, 0.05e-3, 0.05e-3, 0.0, 0.0, 0.0]')
    wait_frames(tr, status)
    wait_tcp_poses(graph)
    ref = uv(tr.last)
    call(graph, '/visual_servo/set_reference')
    px = 0.29 / (4000 * 256)
    q = np.zeros(6)
    q[0] = 40 * px
    ramp_joints(graph, joints, q, duration=1.0)
    tr.wait(lambda m: np.hypot(*(uv(m) - ref)) > 35, since=len(tr) - 1, timeout=10,
            what='the object 40 px off')
    call(graph, '/visual_servo/enable', SetBool, True)
    true_q.wait(lambda m: abs(m.position[0] - q[0]) > 3 * px, since=len(true_q) - 1,
                timeout=20, what='the servo moving the robot')
    n = len(rosout)
    camera.signal(signal.SIGKILL)
    t_kill = time.time_ns()
    camera.wait(10)
    # Judged by the driver's own stamp of each state (its control loop's time, system time
    # here), not by when this probe got it: a loaded probe lags by seconds (a CI run's "held"
    # window began before the kill). Nor by when it was written: the driver's writer process
    # may wait ~2 s writing to the dead camera's shared-memory port (docs/GUARANTEES.md).
    from sem_ros.conversions import stamp_ns
    since, until = t_kill + 1_000_000_000, t_kill + 1_500_000_000
    k0 = len(true_q)
    while len(true_q) == k0 or stamp_ns(true_q.last.header.stamp) < until:
        true_q.wait(since=len(true_q), timeout=10, what='joint states 1.5 s after the kill')
    stamps = [stamp_ns(m.header.stamp) for m in true_q.messages[k0:]]
    held = [m.position[0] for m, s in zip(true_q.messages[k0:], stamps, strict=True)
            if since <= s]
    gap = np.max(np.diff(np.array(stamps))) * 1e-9
    assert len(held) >= 10, (f'{len(held)} joint states stamped from 1.0 to 1.5 s after the '
                             f'kill (largest gap {gap:.3f} s)')
    said = [m.msg for m in rosout.messages[n:] if m.name == 'visual_servo_node']
    spread = (max(held) - min(held)) * 1e9
    print(f'after the kill: {said[:3]} (rate-limited); j1 moved {spread:.1f} nm over '
          f'{len(held)} states stamped from 1.0 s after the kill on')
    last = status.last
    print(f'status after the kill: {last.message}, level {last.level[0]}, frame_input '
          f'{values(last)["frame_input"]}')
    assert max(held) - min(held) < 1e-9, 'the robot moves on without frames'
    assert values(last)['frame_input'].startswith('lost: no frame for')
    assert last.level == DiagnosticStatus.WARN
    graph.start_node('sem_camera_node', *camera_args, name='sem_camera_node_again')
    final = status.wait(lambda m: m.message in ('converged', 'lost') or
                        m.message.startswith('failed'), since=len(status) - 1, timeout=90,
                        what='the move ended')
    print(f'camera back: {final.message}; object {np.hypot(*(uv(tr.last) - ref)):.2f} px '
          'from the reference')
    assert final.message == 'converged', final.message
    settle(tr, ref, status, timeout=30)              # judged by the truth
    # still enabled, holding: SIGTERM ends with a zero velocity
    n = len(cmds)
    servo.signal(signal.SIGTERM)
    assert servo.wait(10) == 0, servo.log_text()
    assert len(cmds) > n and not any(cmds.last.data), 'no zero velocity at the stop'


def test_a_camera_killed_during_the_affine_calibration_ends_the_job(graph, tmp_path):
    """Every job ends: the grid camera SIGKILLed in the middle of the affine calibration, the
    job fails saying why once 5 s went by without a frame, and the robot holds."""
    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    true_q = graph.probe.subscribe('/sim/joint_states', JointState)
    status = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
    graph.start_node('robot_driver_node')
    grid = optical_camera(graph, '-p', 'scene:=grid', '-p', GRID_ARGS,
                          '-p', 'working_distance:=0.05', name='grid_camera')
    graph.start_node('visual_servo_node', '-p', 'mode:=ibvs_calibrated',
                     '-p', f'camera_file:={tmp_path / "camera.yaml"}',
                     '-p', 'calibration_grid:=4', '-p', 'calibration_step:=20e-6',
                     '-p', 'feature_radius:=30.0', *LOADED)
    wait_frames(tr, status)
    wait_tcp_poses(graph)
    call(graph, '/visual_servo/calibrate')
    status.wait(lambda m: m.message == 'calibrating', since=len(status) - 1, timeout=30,
                what='the calibration under way')
    time.sleep(1.0)
    grid.signal(signal.SIGKILL)
    t_kill = time.monotonic()
    end = status.wait(lambda m: m.message != 'calibrating', since=len(status) - 1,
                      timeout=30, what='the end of the calibration')
    print(f'camera killed: {end.message} after {time.monotonic() - t_kill:.1f} s')
    assert end.message.startswith('failed: calibration: no frame for'), end.message
    time.sleep(0.5)
    k = len(true_q)
    true_q.wait_count(k + 40, timeout=10)
    q = np.array([m.position for m in true_q.messages[k:]])
    assert np.ptp(q, axis=0).max() < 1e-9, 'the robot moves on after the job ended'
