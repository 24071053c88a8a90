"""The visual-servo algorithms without ROS: tracking, control laws, calibrations."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from robot_driver_node.backends.base import JointLimits
from robot_driver_node.backends.sim import SimRobot, SimRobotConfig
from sem_core.kinematics import KinematicModel
from visual_servo_node import tracking
from visual_servo_node.acquisition import StageWalk
from visual_servo_node.calibration_jobs import stereo_path
from visual_servo_node.camera_calibration import StereoCalibration, _transform
from visual_servo_node.control import RlsJacobian, clamp, optimal_control
from visual_servo_node.servo import Measurement, OptimalIbvs
from visual_servo_node.tracking import HomographyTracker
from visual_servo_node.trajectories import SHAPES, target_at


def texture(shift=(0.0, 0.0), angle=0.0, n=256, seed=3):
    rng = np.random.default_rng(seed)
    big = cv2.resize(rng.random((70, 70)).astype(np.float32), (3 * n, 3 * n),
                     interpolation=cv2.INTER_CUBIC)
    M = cv2.getRotationMatrix2D((1.5 * n, 1.5 * n), angle, 1.0)
    M[:, 2] += np.array(shift) - n
    img = cv2.warpAffine(big, M, (n, n), flags=cv2.INTER_CUBIC)
    return np.clip(img * 200 + 20, 0, 255).astype(np.uint8)


def lose_features(tr: HomographyTracker, keep: slice) -> None:
    """Only the features ``keep`` left in the tracker (the others lost, as RANSAC drops them)."""
    tr.key_pts, tr.ref_pts, tr.cur_pts, tr.gen = (tr.key_pts[keep], tr.ref_pts[keep],
                                                  tr.cur_pts[keep], tr.gen[keep])


def test_tracker_follows_shift_and_rotation_to_sub_pixel():
    tr = HomographyTracker(texture(), (127.5, 127.5), 80.0)
    for k in range(1, 21):
        res = tr.update(texture((1.5 * k, -0.7 * k), angle=0.5 * k))
        assert res.ok, res.reason
    # the centre of a rotation about (1.5 n, 1.5 n) then shifted: map the reference centre
    M = cv2.getRotationMatrix2D((384.0, 384.0), 10.0, 1.0)
    M[:, 2] += np.array([30.0, -14.0]) - 256
    ref_in_big = np.array([127.5 + 256, 127.5 + 256, 1.0])
    want = M @ ref_in_big
    assert np.hypot(*(np.array(res.centre) - want)) < 0.3
    assert res.inliers >= 12


def test_a_keyframe_registered_a_pixel_off_does_not_move_the_tracked_point():
    """A keyframe's features are placed on the reference by registration, which a frame
    sheared by the scan of a moving object can put a pixel off; the reference's own features
    are exact. At rest, with enough of those still tracked, the point follows them: here the
    keyframe's features are all registered 1 px off along x and y (a servo held an object
    1.41 px from its target by the simulator's truth that way), and the point at rest is within
    0.1 px of the truth; fitted to every inlier (as while it moves) it was 1.21 px off."""
    tr = HomographyTracker(texture(), (127.5, 127.5), 80.0, max_features=100)
    res = tr.update(texture((4.0, 0.0)))
    assert res.ok, res.reason
    kept = slice(0, 20)                                         # most features lost, then
    lose_features(tr, kept)
    tr._new_keyframe(texture((4.0, 0.0)), res.homography)      # a keyframe, as the tracker
    new = tr.gen == 1
    assert tr.redetections == 1 and new.sum() > (~new).sum() >= tr.min_inliers
    tr.ref_pts[new] += np.float32([1.0, 1.0])                  # registered a pixel off
    for k in (*range(5), 4, 4):                # moving, then at rest
        res = tr.update(texture((4.0 + k, 2.0)))
        assert res.ok, res.reason
        if k == 3:
            moving = np.array(res.centre)
    want = np.array([127.5 + 4.0 + 4, 127.5 + 2.0])
    print(f'while moving: {np.hypot(*(moving - want + [1.0, 0.0])):.3f} px from the truth')
    print(f'{(~new).sum()} exact and {new.sum()} keyframe features; the point '
          f'{np.hypot(*(np.array(res.centre) - want)):.3f} px from the truth')
    assert np.hypot(*(np.array(res.centre) - want)) < 0.1


@pytest.mark.parametrize('rules', ['shipped', 'before'])
def test_features_lost_are_renewed_so_a_second_loss_keeps_the_object(rules, monkeypatch):
    """Features that drop out never come back by themselves: the main job's tracker held 12
    of its 17 features for 31 configurations, then lost 5 in one leg and the object with them
    (min_inliers 8). Here a frame flat on one half (a charging flash) takes the features
    there; the tracker takes new ones (a keyframe when a frame loses 20 % of the features, a
    top-up at rest below 90 % of the reference's), so a later flash on the other half leaves
    it enough. With the rules before (a keyframe below 60 % of the keyframe's count only) it
    loses the object."""
    if rules == 'before':
        monkeypatch.setattr(tracking, 'SUDDEN_LOSS', 0.0)
        monkeypatch.setattr(tracking, 'TOP_UP', 0.0)
    img = texture((3.0, 0.0))
    tr = HomographyTracker(texture(), (127.5, 127.5), 40.0, min_inliers=8)
    left, right = img.copy(), img.copy()
    left[:, :128], right[:, 128:] = 90, 90
    for f in [img] * 4 + [left] + [img] * 6:
        res = tr.update(f)
        assert res.ok, res.reason
    err = math.hypot(res.centre[0] - 130.5, res.centre[1] - 127.5)
    print(f'{rules}: {res.inliers} of {tr.ref_count} features after the rest, '
          f'{tr.redetections} keyframes ({tr.top_ups} top-ups), {err:.3f} px from the truth')
    assert err < 0.1
    res = tr.update(right)
    if rules == 'before':
        assert not res.ok
        return
    assert res.ok, res.reason
    for f in [img] * 3:
        assert tr.update(f).ok


def test_features_are_topped_up_at_rest_and_not_at_every_frame():
    """At rest, a tracker near its floor (fewer than FEW × min_inliers features) and below
    90 % of its reference's takes a keyframe on a frame not sheared by motion (after
    REST_FRAMES frames at rest); one that lost none takes none, and one with plenty of
    features (min_inliers 8 here: 34 ≥ 24) is left as it is."""
    img = texture((2.0, 1.0))
    tr = HomographyTracker(texture(), (127.5, 127.5), 40.0, min_inliers=12)
    assert tr.update(img).ok
    n = len(tr.key_pts)
    drop = slice(0, int(0.88 * n))         # 12 % lost: no keyframe (60 % or a 20 % loss)
    lose_features(tr, drop)
    for k in range(tracking.REST_FRAMES + 1):
        res = tr.update(img)
        assert res.ok and tr.top_ups == (1 if k >= tracking.REST_FRAMES - 1 else 0), k
    print(f'{res.inliers} of {tr.ref_count} features after the top-up')
    assert res.inliers >= tracking.TOP_UP * tr.ref_count
    plenty = HomographyTracker(texture(), (127.5, 127.5), 40.0, min_inliers=8)
    assert plenty.update(img).ok
    lose_features(plenty, slice(0, int(0.88 * len(plenty.key_pts))))
    for _ in range(2 * tracking.REST_FRAMES):
        assert plenty.update(img).ok
    assert plenty.top_ups == 0 and plenty.redetections == 0
    tr2 = HomographyTracker(texture(), (127.5, 127.5), 40.0, min_inliers=12)
    for _ in range(4 * tracking.REST_FRAMES):
        assert tr2.update(img).ok
    assert tr2.top_ups == 0                               # nothing lost: nothing to top up


def test_tracker_reports_lost_when_the_texture_goes():
    tr = HomographyTracker(texture(), (127.5, 127.5), 80.0)
    res = tr.update(np.full((256, 256), 90, np.uint8))
    assert not res.ok and res.reason


def test_a_frame_of_another_size_is_lost_with_the_reason_not_a_crash():
    """The camera's width changed after set_reference: KLT raised a cv2 assertion that
    killed the node (issue 20, item 2)."""
    tr = HomographyTracker(texture(), (127.5, 127.5), 80.0)
    res = tr.update(texture()[:, :200].copy())
    assert not res.ok and 'frame size changed from 256×256 to 200×256' in res.reason
    assert tr.update(texture((1.0, 0.0))).ok            # the right size again: tracked


def test_tracker_refuses_a_flat_reference():
    with pytest.raises(ValueError, match='features'):
        HomographyTracker(np.full((128, 128), 50, np.uint8), (64, 64), 40.0)


def test_optimal_control_is_the_damped_least_squares_step():
    J = np.array([[2.0, 0.3], [-0.1, 1.5]])
    e = np.array([4.0, -2.0])
    T = 0.03
    u = optimal_control(J, e, T, np.eye(2), np.zeros((2, 2)))
    np.testing.assert_allclose(T * J @ u, -e, atol=1e-9)     # L = 0: one-step dead-beat
    damped = optimal_control(J, e, T, np.diag([0.9, 0.9]), np.diag([0.025, 0.05]))
    assert np.linalg.norm(damped) < np.linalg.norm(u)


def test_rls_learns_the_jacobian_and_accounts_for_a_moving_target():
    rng = np.random.default_rng(0)
    J_true = np.array([[1.6e5, 0.2e5], [-0.3e5, 1.5e5]])
    rls = RlsJacobian(np.array([[0.8e5, 0.0], [0.0, 0.8e5]]), 0.95, 1e12)
    theta, t = np.zeros(2), 0.0
    target0 = np.array([100.0, 50.0])
    for _ in range(60):
        theta = theta + rng.normal(0, 5e-6, 2)
        t += 0.03
        target = target0 + np.array([20.0 * t, -5.0 * t])              # the target moves
        f = J_true @ theta + [320.0, 240.0]
        J = rls.update(theta, f - target, target, t)
    np.testing.assert_allclose(J, J_true, rtol=0.02)


def _uncalibrated_step(play, seed: int) -> float:
    """50 px of step on a camera of 0.566 µm pixels (the SEM at ×1000) by the uncalibrated
    law from a Jacobian 20 % too small, on the simulated robot (its dynamics, encoders on the
    drives, 2 µm of play on the stages); the frame shows the stages at mid-frame, the command
    is applied at its end. The image error after 2.5 s [px]."""
    root = Path(__file__).resolve().parents[1]
    drv = yaml.safe_load((root / 'config' / 'robot_driver_node.yaml').read_text())[
        '/**']['ros__parameters']
    lim = JointLimits(*(np.array(drv[k]) for k in (
        'position_min', 'position_max', 'continuous', 'max_velocity', 'max_acceleration')))
    robot = SimRobot(KinematicModel.load(root / 'config' / 'robot_true.yaml'),
                     SimRobotConfig(lim, seed=seed))
    rng = np.random.default_rng(seed)
    J_true = np.eye(2) / 0.566e-6
    J0 = 0.8 * J_true
    law = OptimalIbvs(J0, [0, 1], np.diag([0.9, 0.9]), np.diag([0.025, 0.05]), 7 / 33,
                      RlsJacobian(J0, 0.95, 1e12, play))
    T, t = 0.057, 0.0
    robot.update(t)
    s0 = robot.true_positions()[:2].copy()
    target = np.array([305.5, 255.5])
    for _ in range(44):
        robot.update(t + T / 2)
        f = 255.5 + J_true @ (robot.true_positions()[:2] - s0) + rng.normal(0, 0.05, 2)
        t += T
        robot.update(t)
        cmd = law.command(Measurement(f, target, robot.read()[0], 0.566e-6, t, T))
        robot.set_velocity(clamp(cmd.qdot, np.array(drv['max_velocity'], dtype=float)))
    return float(np.hypot(*(f - target)))


def test_the_uncalibrated_law_learns_from_the_stages_behind_their_play():
    """A drive reversing inside its play moves nothing in the image; fed to the Jacobian
    estimate as motion it taught Ĵ that the axis does not move the image, and the damped law
    stalled pixels short (the SEM benchmark at ×1000: 6.2 px, 2 µm of play being 3.5 px).
    Through the dead band (``RlsJacobian(play=…)``) every run settles."""
    play = np.array([2e-6, 2e-6])
    with_play = [_uncalibrated_step(play, seed) for seed in range(6)]
    drives = [_uncalibrated_step(None, seed) for seed in range(6)]
    print(f'final error with the play {np.round(with_play, 2).tolist()} px, on the drives '
          f'{np.round(drives, 2).tolist()} px')
    assert max(with_play) < 0.5, with_play
    assert max(drives) > 1.0, drives          # the runs do cross the play


def test_clamp_scales_the_whole_vector():
    v = clamp(np.array([2e-3, 1e-3, 0.0]), np.array([1e-3, 1e-3, 1e-3]))
    np.testing.assert_allclose(v, [1e-3, 0.5e-3, 0.0])
    np.testing.assert_allclose(clamp(np.array([1e-4, 0, 0]), np.ones(3)), [1e-4, 0, 0])


def test_stereo_calibration_recovers_the_cameras_and_the_depth():
    rng = np.random.default_rng(1)
    world = np.array([-3.2e-3, 6.3e-3, 8.5e-3]) + rng.uniform(-60e-6, 60e-6, (20, 3))
    M1 = _transform(np.r_[Rotation.from_euler('xyz', [0.3, -1.2, 0.5]).as_rotvec(),
                          [1e-3, -2e-3, 5e-3]])
    M2 = _transform(np.r_[Rotation.from_euler('xyz', [1.2, 0.2, -0.4]).as_rotvec(),
                          [-1e-3, 3e-3, 2e-3]])

    def project(M, noise):
        return (world @ M[:3, :3].T + M[:3, 3])[:, :2] + rng.normal(0, noise, (20, 2))

    calib = StereoCalibration.fit(project(M1, 0.1e-6), project(M2, 0.1e-6), world, starts=5)
    assert max(calib.residual) < 0.3e-6
    np.testing.assert_allclose(calib.c1_M_w[:3, :3], M1[:3, :3], atol=0.01)
    # depth differences of camera 1 along its axis are reconstructed from camera 2
    p = world[3]
    c1 = (M1[:3, :3] @ p + M1[:3, 3])
    c2 = (M2[:3, :3] @ p + M2[:3, 3])
    z0 = (M1[:3, :3] @ world[0] + M1[:3, 3])[2]
    z = calib.depth(c1[:2], c2[:2]) - calib.depth(*(
        (M[:3, :3] @ world[0] + M[:3, 3])[:2] for M in (M1, M2)))
    assert z == pytest.approx(c1[2] - z0, abs=0.5e-6)


def test_stereo_path_is_short_and_inside_the_box():
    path = stereo_path(30, 100e-6, seed=2)
    assert len(path) == 30 and np.all(path[0] == 0)
    assert np.max(np.abs(path)) <= 100e-6
    steps = [np.linalg.norm(b - a) for a, b in itertools.pairwise(path)]
    assert np.mean(steps) < 100e-6


def test_stage_walk_takes_a_frame_after_settling_at_each_set_point():
    tol = np.full(6, 1e-7)
    walk = StageWalk([np.full(6, 1e-5), np.full(6, 2e-5)], np.full(6, 5e-6), tol, settle=0.1)
    assert np.allclose(walk.setpoint(), 0.5e-5)                   # via-point first
    walk.joints(np.full(6, 0.5e-5), np.zeros(6), 0.0)
    assert np.allclose(walk.setpoint(), 1e-5)
    walk.joints(np.full(6, 1e-5), np.zeros(6), 1.0)
    assert not walk.frame(1.05, 'early')                          # not settled
    assert walk.frame(1.2, 'a')
    assert walk.progress == (1, 2) and not walk.done
    walk.joints(np.full(6, 1.5e-5), np.zeros(6), 2.0)
    walk.joints(np.full(6, 2e-5), np.zeros(6), 2.1)
    assert walk.frame(2.3, 'b') and walk.done
    assert [d for _, d in walk.samples] == ['a', 'b']


@pytest.mark.parametrize('shape', SHAPES)
def test_trajectories_are_periodic_and_of_their_size(shape):
    pts = np.array([target_at(shape, t, (100.0, 80.0), 40.0, 2.0)
                    for t in np.linspace(0, 2.0, 201)])
    if shape != 'step':
        np.testing.assert_allclose(pts[0], pts[-1], atol=1e-6)
    assert np.ptp(pts[:, 0]) == pytest.approx(0.0 if shape == 'step' else 40.0, abs=0.5)
    with pytest.raises(ValueError):
        target_at('spiral', 0.0, (0, 0), 1.0, 1.0)


def test_centring_moves_the_tcp_against_the_camera_frame_error_including_depth():
    """The SEM frame: camera x, y = world x, y, z along the beam (WD); the robot base is
    rotated by pitch π/2 in it (config/sem_camera_node.yaml), so ⁰R_c = Ry(−π/2). An object
    seen 10 px right, 5 px low and 3 µm too deep must move left, up and towards the lens."""
    from sem_core.kinematics import KinematicModel
    from visual_servo_node.servo import HomographyCentering

    model = KinematicModel.load(Path(__file__).resolve().parents[1] / 'config'
                                / 'robot_nominal.yaml')
    R_world_base = Rotation.from_euler('xyz', [0.0, np.pi / 2, 0.0]).as_matrix()
    law = HomographyCentering(model, R_world_base.T, gain=2.0, depth_gain=1.0)
    q = np.zeros(6)
    cmd = law.command(Measurement(np.array([137.5, 132.5]), np.array([127.5, 127.5]), q, 1e-7,
                                  depth_error=3e-6))
    _, A = model.prismatic_map(q)
    v_world = R_world_base @ (A @ cmd.qdot[:3])
    np.testing.assert_allclose(v_world, -2.0 * np.array([10e-7, 5e-7, 3e-6]), atol=1e-15)
    assert not np.any(cmd.qdot[3:])
    # with revolute motion, the feed-forward cancels the TCP velocity it causes
    qd = np.array([0, 0, 0, 0.0, 0.0, 0.01])
    still = law.command(Measurement(np.array([127.5, 127.5]), np.array([127.5, 127.5]), q,
                                    1e-7, depth_error=0.0, qdot=qd))
    J = model.jacobian(q)[:3]
    np.testing.assert_allclose(J @ (still.qdot + qd), 0.0, atol=1e-15)


def _play_rig(crossing_s=0.3, lag=0.0):
    """One stage behind a 2 µm play, driven by velocity in 10 ms steps; joint readings of the
    drive ``lag`` s old. Returns a stepper: step(v_wanted) -> (drive, stage)."""
    from sem_core.transmission import follow_play
    from visual_servo_node.control import PlayCrossing

    play = np.array([2e-6])
    pc = PlayCrossing(play, crossing=crossing_s, persist=3)
    state = {'t': 0.0, 'drive': np.zeros(1), 'stage': np.zeros(1), 'log': []}
    pc.joints(state['drive'], 0.0)

    def step(v_wanted, frames=1, dt=0.01, per_frame=10):
        for _ in range(frames):
            pc.wanted(v_wanted)
            for _ in range(per_frame):
                v = pc.command(np.asarray(v_wanted, dtype=float), state['t'])
                pc.sent(state['t'], v)
                state['drive'] = state['drive'] + v * dt
                state['stage'] = follow_play(state['stage'], state['drive'], play)
                state['t'] += dt
                state['log'].append((state['t'], state['drive'].copy()))
                old = [d for t, d in state['log'] if t <= state['t'] - lag + 1e-12]
                if old:
                    pc.joints(old[-1], state['t'] - lag)
        return state['drive'][0], state['stage'][0]
    return step


@pytest.mark.parametrize('lag', [0.0, 0.2])
def test_play_crossing_takes_up_a_reversal_without_pushing_the_stage(lag):
    step = _play_rig(lag=lag)
    drive, stage = step([1e-6], frames=30)               # +1 µm/s for 3 s: engaged on +
    assert drive - stage == pytest.approx(1e-6, abs=1e-9)
    stage_before = stage
    drive, stage = step([-1e-9], frames=3)                # a tiny reversal: 3 frames to count
    drive, stage = step([-1e-9], frames=6)                # then the drive crosses the play
    # the drive is at the other side of the play, the stage was not pushed beyond the
    # servo's own 1 nm/s (0.9 s: < 1 nm) — with 0.2 s old readings too
    assert drive - stage == pytest.approx(-1e-6, abs=0.05e-6)
    assert abs(stage - stage_before) < 5e-9
    step([-1e-6], frames=10)
    _, stage2 = step([-1e-6], frames=10)
    assert stage2 < stage - 0.5e-6                        # and then it moves the stage


def test_play_crossing_ignores_alternating_noise():
    step = _play_rig()
    step([1e-6], frames=30)
    start = step([0.0], frames=1)
    for k in range(40):                                   # a sign that flips every frame
        drive, _ = step([(-1) ** k * 2e-9], frames=1)
    assert abs(drive - start[0]) < 0.2e-6                 # never crossed the 2 µm play


def _object_over_background(shift, size=256, radius=40):
    """A bright textured disc (the object) shifted by ``shift`` px over a darker textured
    static background, both sharp: what a disc of features also covers."""
    rng = np.random.default_rng(4)
    bg = np.full((size, size), 70.0)
    for _ in range(400):                        # static squares: strong corners
        x, y = rng.integers(0, size - 6, 2)
        bg[y:y + 5, x:x + 5] += rng.uniform(-40, 40)
    tex = np.full((size, size), 185.0)
    for _ in range(60):
        x, y = rng.integers(size // 2 - radius, size // 2 + radius - 6, 2)
        tex[y:y + 5, x:x + 5] += rng.uniform(-50, 50)
    M = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
    tex = cv2.warpAffine(tex, M, (size, size), flags=cv2.INTER_LINEAR)
    disc = np.zeros((size, size), np.float32)
    cv2.circle(disc, (size // 2, size // 2), radius, 1.0, -1)
    disc = cv2.warpAffine(cv2.GaussianBlur(disc, (0, 0), 0.7), M, (size, size))
    img = bg * (1 - disc) + tex * disc + rng.normal(0, 2.0, (size, size))
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.mark.parametrize('segment', [True, False])
def test_features_only_on_the_object_follow_it_over_a_static_background(segment):
    """The object moves 24 px over a sharp static background inside the feature disc: with
    features from the object's segmented region the tracked point follows it; with the whole
    disc, background features pull the homography toward no motion (or lose the object)."""
    c = (127.5, 127.5)
    trk = HomographyTracker(_object_over_background((0, 0)), c, 90.0, segment=segment)
    print(f'{trk.segmentation}: {len(trk.ref_pts)} features')
    res = None
    for k in range(1, 13):
        res = trk.update(_object_over_background((2.0 * k, -1.0 * k)))
        if not res.ok:
            break
    err = math.inf if not res.ok else float(np.hypot(res.centre[0] - c[0] - 24.0,
                                                     res.centre[1] - c[1] + 12.0))
    print(f'segment={segment}: {"lost: " + res.reason if not res.ok else f"{err:.2f} px off"}')
    if segment:
        assert trk.segmentation.startswith('segmented') and err < 0.3
    else:
        assert err > 3.0


def test_joint_buffer_interpolates_at_frame_times_and_restarts_with_a_new_clock():
    from visual_servo_node.loop import JointBuffer

    b = JointBuffer(span=5.0, hold=0.5)
    assert not b and b.at(1.0) is None and b.velocities_at(1.0) is None
    for k in range(11):                                   # 0 … 1 s, j1 at 1 mm/s
        assert b.add(0.1 * k, np.array([1e-4 * k, 0, 0, 0, 0, 0]), np.full(6, float(k))) is None
    np.testing.assert_allclose(b.at(0.55)[0], 0.55e-3)      # interpolated
    np.testing.assert_allclose(b.at(1.3)[0], 1e-3)          # held past the newest …
    assert b.at(1.6) is None and b.at(-0.1) is None         # … but not beyond ``hold``
    assert b.lags(1.2) and not b.lags(0.5) and not b.lags(7.0)
    assert b.velocities_at(0.31)[0] == 3.0
    assert 'older than the last ones' in b.add(0.5, np.zeros(6), np.zeros(6))
    assert b.newest[0] == pytest.approx(1.0)
    assert b.add(-100.0, np.zeros(6), np.zeros(6)) is None    # a new clock: history restarts
    assert b.newest[0] == -100.0 and b.at(0.5) is None
    for k in range(80):                                   # only ``span`` seconds are kept
        b.add(-100.0 + 0.1 * (k + 1), np.zeros(6), np.zeros(6))
    assert b.at(-99.5) is None


def test_frame_clock_period_age_and_staleness():
    """The period is the median stamp interval; a frame's age counts from its end (stamps are
    mid-frame); the staleness limit grows with the arrival interval of a slow camera."""
    from visual_servo_node.loop import FrameClock

    c = FrameClock()
    assert c.period is None and c.max_age(2.0) is None and c.silence(1.0) is None
    for k in range(5):
        assert c.add(0.1 * k, 0.1 * k + 0.02)
    assert not c.add(0.3, 1.0)                             # not newer: not kept
    assert c.period == pytest.approx(0.1)
    assert c.age(0.4, 0.5) == pytest.approx(0.05)
    assert c.max_age(2.0) == pytest.approx(0.2)
    assert c.stale(0.4, 0.5, 2.0) is None
    age, limit = c.stale(0.1, 0.5, 2.0)
    assert age == pytest.approx(0.35) and limit == pytest.approx(0.2)
    assert c.silence(1.0) == pytest.approx(0.58)
    slow = FrameClock()
    for k in range(5):                                     # stamps 0.1 s apart, arrivals 0.3 s
        slow.add(0.1 * k, 0.3 * k)
    assert slow.max_age(2.0) == pytest.approx(0.6)


def test_setpoint_ramp_moves_at_its_speed_then_holds_and_never_jumps_after_a_stall():
    from visual_servo_node.acquisition import SetpointRamp

    r = SetpointRamp(np.zeros(6), 1e-3, now=0.0)
    target = np.array([3e-4, 4e-4, 0.0, 0.0, 0.0, 0.1])      # 0.5 mm away on j1-j2
    np.testing.assert_allclose(r.step(target, 0.1)[:2], [0.6e-4, 0.8e-4])   # 0.1 mm in 0.1 s
    assert np.linalg.norm(r.step(target, 10.0)[:3]) == pytest.approx(0.3e-3)  # 0.2 s at most
    for k in range(4):
        r.step(target, 10.1 + 0.1 * k)
    np.testing.assert_allclose(r.step(target, 11.0), target)    # there, and held


def test_the_servo_state_gives_the_status_message():
    from visual_servo_node.loop import ServoState

    assert ServoState.CONVERGED.message() == 'converged'
    assert ServoState.FAILED.message('control law: singular') == 'failed: control law: singular'
    assert [s.value for s in ServoState] == ['idle', 'servoing', 'converged', 'lost', 'failed',
                                             'cancelled', 'calibrating', 'calibrated']


def test_a_status_message_parses_back_into_its_state():
    """What the calibration node reads from the servo's status, and its own words."""
    from calibration_node.state import CalibrationState
    from visual_servo_node.loop import ServoState

    assert ServoState.parse('failed: control law: singular') == (ServoState.FAILED,
                                                                 'control law: singular')
    assert ServoState.parse('lost') == (ServoState.LOST, '')
    assert ServoState.LOST.message('ignored: only a failure says why') == 'lost'
    assert ServoState.parse('tracking 3 objects') == (None, 'tracking 3 objects')
    state = CalibrationState.ACQUIRED
    assert state.message('50 of 50 configurations') == 'acquired: 50 of 50 configurations'
    assert CalibrationState.parse(state.message('50 of 50')) == (state, '50 of 50')
