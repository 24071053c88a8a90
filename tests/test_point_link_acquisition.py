"""The point-link acquisition logic (ROS-free), closed on an ideal simulated servo.

The fake loop stands for the camera, the servo and the robot of the graph: the robot has the
true kinematics, the servo sees the true TCP's offset from the fixed point (in the camera
frame, with a little noise) and removes half of it per frame on the stages, as the real one
does over several frames. The acquisition only sees the joints and those errors.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from helpers.procedures import carry_out as answered_by
from helpers.robot_sim import play, sim_robot

from calibration_node.acquisition import (
    AcquisitionSettings,
    Convergence,
    PointLinkAcquisition,
    centred,
    compensate_backlash,
    design_orientations,
    despiked_last,
    leg_trajectory,
    sinusoid_trajectory,
    take_up_play,
)
from calibration_node.point_link import PAPER_RANGES, PointLinkSolver, open_loop_error
from calibration_node.procedure import ProcedureFailed
from sem_core.kinematics import KinematicModel
from sem_core.transmission import follow_play

ROOT = Path(__file__).resolve().parents[1]
R_CAM = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])   # rpy (0, −π/2, 0)
PX = 0.29 / (4000 * 256)


@pytest.fixture(scope='module')
def models():
    return (KinematicModel.load(ROOT / 'config' / 'robot_nominal.yaml'),
            KinematicModel.load(ROOT / 'config' / 'robot_true.yaml'))


def test_designs_cover_the_ranges_in_short_steps():
    th = design_orientations(50, PAPER_RANGES)
    assert th.shape == (50, 3)
    assert np.all(np.abs(th) <= PAPER_RANGES / 2 + 1e-12)
    # every joint reaches (nearly) both ends of its range
    assert np.all(th.max(axis=0) > 0.45 * PAPER_RANGES)
    assert np.all(th.min(axis=0) < -0.45 * PAPER_RANGES)
    steps = np.abs(np.diff(np.vstack([np.zeros(3), th]), axis=0)).max(axis=1)
    assert math.degrees(steps.max()) < 4.0
    lhs = design_orientations(40, PAPER_RANGES, seed=3, kind='random')
    for j in range(3):       # a Latin hypercube: each of the 40 strata of each joint once
        strata = np.floor((lhs[:, j] / PAPER_RANGES[j] + 0.5) * 40).astype(int)
        assert sorted(strata.tolist()) == list(range(40))
    with pytest.raises(ValueError):
        design_orientations(5, PAPER_RANGES, kind='grid')


def test_legs_and_validation_motion_hold_the_model_tcp(models):
    nominal, _ = models
    q0 = np.array([1e-4, -2e-4, 3e-4, 0.01, -0.02, 0.1])
    p = nominal.tcp_position(q0)
    leg = leg_trajectory(nominal, q0, q0[3:] + np.array([0.0, 0.0, math.radians(2.0)]),
                         speed=math.radians(1.0))
    assert leg[-1][0] == pytest.approx(2.0)
    assert leg[-1][1][5] == pytest.approx(q0[5] + math.radians(2.0))
    for _, q in leg:
        assert np.linalg.norm(nominal.tcp_position(q) - p) < 1e-12
    motion = sinusoid_trajectory(nominal, q0, PAPER_RANGES, period=60.0)
    times = np.array([t for t, _ in motion])
    qs = np.array([q for _, q in motion])
    assert times[-1] == pytest.approx(60.0)
    assert np.allclose(qs[-1], q0, atol=1e-12)                 # back where it started
    assert np.abs(qs[0, 3:] - q0[3:]).max() < math.radians(0.01)   # starts at rest
    span = qs[:, 3:].max(axis=0) - qs[:, 3:].min(axis=0)
    assert np.all(span > 0.95 * PAPER_RANGES)
    for q in qs[::20]:
        assert np.linalg.norm(nominal.tcp_position(q) - p) < 1e-12


def test_convergence_needs_consecutive_good_frames_and_corrects_the_record(models):
    nominal, _ = models
    s = AcquisitionSettings(converge_px=0.5, depth_tolerance=3e-6, converge_frames=3,
                            average_frames=4)
    c = Convergence(s)
    q = np.array([0.0, 0.0, 0.0, 0.02, 0.01, 0.3])
    for _ in range(2):
        c.frame(0.2, np.array([0.0, 0.0, 1e-6]), q)
    c.frame(0.9, np.zeros(3), q)                              # one bad frame: start again
    assert not c.converged and not c.window
    for _ in range(3):
        c.frame(0.2, np.array([0.0, 0.0, 10e-6]), q)          # depth mean 10 µm: not yet
    assert not c.converged
    c.reset()
    e = np.array([0.05e-6, -0.03e-6, 2e-6])
    for _ in range(3):
        c.frame(0.3, np.array([0.0, 0.0, math.nan]), q)       # depth not measured
    assert c.converged
    for _ in range(4):
        c.frame(0.3, e, q)
    assert c.averaged
    rec = centred(np.mean(c.samples, axis=0), c.residual(), nominal, R_CAM)
    # the model's TCP at the record is where the TCP was minus its measured offset
    assert np.linalg.norm(nominal.tcp_position(rec) - (nominal.tcp_position(q) - R_CAM @ e)) \
        < 1e-12
    assert np.allclose(rec[3:], q[3:])


def test_a_jump_of_the_depth_fit_is_not_recorded_as_the_residual():
    """The recorded depth residual is the last depth fit unless it jumped away from the
    series (as autofocus tracking's parabola does now and then by tens of µm)."""
    rng = np.random.default_rng(3)
    series = list(-9e-6 + 0.2e-6 * np.arange(12) + rng.normal(0.0, 0.3e-6, 12))
    assert despiked_last(series) == series[-1]                  # a slow drift is kept
    spiked = [*series, series[-1] - 63e-6]
    assert despiked_last(spiked) == pytest.approx(np.median(spiked[-3:]))
    assert abs(despiked_last(spiked) - series[-1]) < 2e-6
    assert despiked_last(spiked[-2:]) == spiked[-1]            # too few to judge
    s = AcquisitionSettings(converge_px=0.5, converge_frames=2, average_frames=3)
    c = Convergence(s)
    q = np.zeros(6)
    for v in series:                       # each fit seen on two frames: counted once
        c.frame(0.2, np.zeros(3), q, v)
        c.frame(0.2, np.zeros(3), q, v)
    c.frame(0.9, np.zeros(3), q)           # an image excursion restarts the count …
    assert not c.converged and len(c.measured) == len(series)   # … not the depth series
    for _ in range(5):
        c.frame(0.2, np.zeros(3), q, spiked[-1])
    assert c.averaged
    assert c.residual()[2] == pytest.approx(np.median(spiked[-3:]))


def _run(acq, true, p, noise=0.0, gain=0.5, stuck=False, seed=0, max_steps=200000,
         legs=None, depth_gain=1.0, frames=None, actions=None, kick=None):
    """Drive the acquisition with an ideal servo on the true robot; returns the steps.
    ``legs``: a list that gets (how the legs' model was refined, start q, trajectory, its
    speed, the drift rates it was planned from) per leg. The servo's depth axis moves
    ``depth_gain`` of the gain, nothing while the acquisition holds it; ``frames`` gets
    (the depth axis driven, the TCP's true camera frame error) per servoed frame,
    ``actions`` the kind of every action; ``kick``: a camera-frame offset [m] that every leg
    leaves the TCP off by."""
    rng = np.random.default_rng(seed)
    q = np.array(acq.start, dtype=float)
    servo, depth_on, t, dt = False, True, 0.0, 0.5
    for step in range(max_steps):
        t += dt
        if servo:
            e_base = true.tcp_position(q) - p
            e_cam = R_CAM.T @ e_base + rng.normal(0.0, noise, 3)
            if frames is not None:
                frames.append((depth_on, R_CAM.T @ e_base))
            acq.servo_frame(float(np.hypot(*e_cam[:2]) / PX), e_cam, q)
            if not stuck:
                _, A = true.prismatic_map(q)
                axes = np.array([1.0, 1.0, depth_gain if depth_on else 0.0])
                q[:3] -= gain * np.linalg.solve(A, R_CAM @ (axes * e_cam))
        action = acq.step(t, q)
        if action is not None and actions is not None:
            actions.append(action.kind)
        if action is None:
            if acq.phase == 'done':
                return step
            continue
        if action.kind == 'depth_axis':
            depth_on = bool(action.value)
        if action.kind == 'trajectory':
            servo = False
            if legs is not None:
                legs.append((acq.refined, q.copy(), action.value, acq.leg_speed(),
                             list(acq.drift_rates)))
            q = np.array(action.value[-1][1], dtype=float)    # the robot follows the leg
            if kick is not None:
                q[:3] += np.linalg.solve(true.prismatic_map(q)[1], R_CAM @ np.asarray(kick))
        elif action.kind == 'servo':
            servo = True
    raise AssertionError(f'not done after {max_steps} steps (phase {acq.phase})')


def test_acquisition_on_an_ideal_loop_calibrates_the_robot(models):
    nominal, true = models
    start = np.zeros(6)
    p = true.tcp_position(start)
    s = AcquisitionSettings(n_configurations=30, converge_px=0.5, converge_frames=3,
                            average_frames=5, speed=math.radians(0.25),
                            speed_refined=math.radians(2.0), leg_drift=2e-6)
    acq = PointLinkAcquisition(nominal, s, start, R_CAM)
    legs = []
    _run(acq, true, p, noise=0.02e-6, legs=legs)
    assert len(acq.recorded) == 30 and not acq.skipped
    assert acq.refined.startswith('point-link')              # the legs' model was refined
    kinds = {how.split(' ')[0] for how, *_ in legs}
    assert kinds == {'', 'tool', 'point-link'}, kinds
    fast = 0
    for k, (how, q0, traj, speed, rates) in enumerate(legs):
        largest = float(np.max(np.abs(traj[-1][1][3:] - q0[3:])))
        assert traj[-1][0] == pytest.approx(max(largest / speed, 0.05), rel=1e-9)
        if not how or not rates:                  # the nominal model: the slow legs
            assert speed == s.speed
        else:                                     # a refined one: as its drift allows
            assert speed == pytest.approx(np.clip(s.leg_drift / max(rates), s.speed,
                                                  s.speed_refined), rel=1e-9)
            fast += speed > 1.5 * s.speed
        if 0 < k < len(legs) - 1 and largest >= s.max_leg / 2:   # its drift, measured
            x0, x1 = true.tcp_position(q0), true.tcp_position(traj[-1][1])
            drift = np.linalg.norm((R_CAM.T @ (x1 - x0))[:2]) / largest
            assert legs[k + 1][4][-1] == pytest.approx(drift, rel=0.1, abs=2e-5)
    print(f'{len(legs)} legs, {fast} of them faster than {math.degrees(s.speed):.2f} deg/s '
          f'(measured drift {min(acq.drift_rates) * 1e6 * math.pi / 180:.2f}-'
          f'{max(acq.drift_rates) * 1e6 * math.pi / 180:.2f} µm/deg at the end)')
    assert fast > len(legs) / 3
    q = np.array(acq.recorded)
    spread = np.linalg.norm(np.array([true.tcp_position(qi) for qi in q]) - p, axis=1)
    assert spread.max() < 0.1e-6                              # the records hold the point
    res = PointLinkSolver(nominal).solve(q, folds=0)
    err = open_loop_error(res.model, true)
    print(f'ideal loop, 30 configurations: open-loop error {err * 1e6:.3f} µm '
          f'(nominal {open_loop_error(nominal, true) * 1e6:.1f} µm)')
    assert err < 1e-6


def test_the_depth_axis_is_held_while_the_joints_are_averaged(models):
    """hold_depth: once a configuration has converged the servo's depth axis is held (the
    image axes still servo) until it is recorded, and driven again before the next leg; the
    object stands still along the beam over the averaged frames, and the record removes the
    depth left over, measured there. Each leg leaves the object 5 µm off along the beam and
    a slow depth axis (0.1 of the gain) leaves tens of micrometres at convergence. The legs
    run by the true model; the records' correction goes through the nominal stage axes
    (2.2 % off) until the running model is a point-link solution, then through its axes
    (here the true ones), and so does every earlier record's again."""
    nominal, true = models
    start = np.zeros(6)
    p = true.tcp_position(start)

    def acquire(refined, frames=None, actions=None):
        s = AcquisitionSettings(n_configurations=4, converge_px=0.5, depth_tolerance=1e-4,
                                converge_frames=3, average_frames=8, hold_depth=True,
                                refine_after=10 ** 9)
        design = design_orientations(50, s.ranges)[:4]    # the experiment's first four
        acq = PointLinkAcquisition(nominal, s, start, R_CAM, design=design)
        acq.model, acq.refined = true, refined
        _run(acq, true, p, depth_gain=0.1, frames=frames, actions=actions,
             kick=np.array([0.0, 0.0, 5e-6]))
        spread = np.linalg.norm(np.array([true.tcp_position(qi) for qi in acq.recorded]) - p,
                                axis=1)
        return acq, spread, s

    frames, actions = [], []
    acq, spread, s = acquire('point-link solution of 20 configurations', frames, actions)
    assert acq.stage_axes is true
    assert len(acq.recorded) == 4 and not acq.skipped
    # per configuration: held after convergence, recorded, driven again before the next leg
    seq = [a for a in actions if a in ('depth_axis', 'recorded', 'trajectory')]
    text = ' '.join(seq)
    assert text.count('depth_axis recorded') == 4, text
    assert text.count('recorded depth_axis trajectory') == 3, text
    assert not acq.depth_axis                      # the node drives it again after the last
    held = [e for on, e in frames if not on]
    assert len(held) >= 4 * s.average_frames
    runs, cur = [], []
    for on, e in frames:                           # each stretch of held frames
        if not on:
            cur.append(e[2])
        elif cur:
            runs.append(cur)
            cur = []
    runs.append(cur)
    assert len(runs) == 4
    left = [abs(r[0]) for r in runs]
    assert min(left) > 1e-6, left                  # depth left at convergence …
    assert max(np.ptp(r) for r in runs) < 1e-12    # … and still while held
    plain, spread0, _ = acquire('tool fitted to 3 configurations')
    assert plain.stage_axes is nominal
    print(f'depth left at convergence {np.round(np.array(left) * 1e6, 2).tolist()} µm; '
          f'records within {spread.max() * 1e9:.1f} nm of the point through the point-link '
          f'stage axes, {spread0.max() * 1e9:.0f} nm through the nominal ones')
    assert spread.max() < 0.05e-6
    assert spread0.max() > 0.01 * max(left)
    # a point-link solution found later centres the earlier records again through its axes
    plain.model, plain.refined = true, 'point-link solution of 20 configurations'
    plain.recentre_records()
    again = np.linalg.norm(np.array([true.tcp_position(qi) for qi in plain.recorded]) - p,
                           axis=1)
    print(f'centred again through the point-link axes: within {again.max() * 1e9:.1f} nm')
    assert again.max() < 0.05e-6


def test_a_configuration_that_never_converges_is_skipped_not_recorded(models):
    nominal, true = models
    start = np.zeros(6)
    s = AcquisitionSettings(n_configurations=3, timeout=20.0)
    acq = PointLinkAcquisition(nominal, s, start, R_CAM)
    _run(acq, true, true.tcp_position(start) + np.array([5e-6, 0.0, 0.0]), stuck=True)
    assert acq.recorded == [] and acq.skipped == [0, 1, 2]
    assert acq.reason.startswith('0 of 3 configurations recorded, 3 skipped')


def _carry_out(acq, procedure, true, p, stuck=False, dt=0.5):
    """The node's part, on the ideal loop: every step of ``acq``'s procedure carried out (the
    servo removes half the error per poll while on); returns the kinds seen and the value."""
    state = {'q': np.zeros(6), 'servo': True, 't': 0.0}

    def answer(step):
        q = state['q']
        if step.kind == 'servo':
            state['servo'] = step.value
        elif step.kind == 'trajectory':
            assert not state['servo'], 'a leg sent while the servo was on'
            state['q'] = np.array(step.value[-1][1], dtype=float)
        elif step.kind == 'poll':
            state['t'] += dt
            seen = (state['t'], q.copy())
            if state['servo']:
                e_cam = R_CAM.T @ (true.tcp_position(q) - p)
                acq.servo_frame(float(np.hypot(*e_cam[:2]) / PX), e_cam, q.copy())
                if not stuck:
                    q[:3] -= 0.5 * np.linalg.solve(true.prismatic_map(q)[1], R_CAM @ e_cam)
            return seen
        return None
    return answered_by(procedure, answer, max_steps=200000)


def test_the_acquisition_as_a_procedure_pauses_the_servo_for_every_leg(models):
    nominal, true = models
    start = np.zeros(6)
    p = true.tcp_position(start)
    s = AcquisitionSettings(n_configurations=6, converge_px=0.5, converge_frames=3,
                            average_frames=5, timeout=1e4)
    acq = PointLinkAcquisition(nominal, s, start, R_CAM)
    kinds, reason = _carry_out(acq, acq.procedure(), true, p)
    assert kinds.count('recorded') == 6 and len(acq.recorded) == 6 and not acq.skipped
    assert reason == acq.reason
    moves = [x for x in kinds if x in ('servo', 'trajectory')]
    assert moves.count('trajectory') > 6
    assert all(a == 'servo' for a, b in itertools.pairwise(moves) if b == 'trajectory')
    # a move (the validation's): its configuration reached, nothing recorded …
    far = np.array([np.radians([0.5, 0.5, 3.0])])
    move = PointLinkAcquisition(nominal, s, start, R_CAM, design=far)
    kinds, _ = _carry_out(move, move.procedure('the move', moves_only=True), true, p)
    assert 'recorded' not in kinds and len(move.recorded) == 1
    # … and a move that never converges fails the procedure, naming what it was for
    s.timeout = 20.0
    stuck = PointLinkAcquisition(nominal, s, start, R_CAM, design=far)
    with pytest.raises(ProcedureFailed, match='the move: configuration 1 did not converge'):
        _carry_out(stuck, stuck.procedure('the move', moves_only=True), true,
                   p + np.array([5e-6, 0.0, 0.0]), stuck=True)


def test_backlash_lead_puts_the_stage_on_its_target():
    """A stage behind 2 µm of play follows a sinusoid of ±100 µm: commanded directly it lags
    by half the play (1 µm) after every reversal; with the lead of compensate_backlash it is
    within 0.1 µm of the target throughout."""
    play = np.array([2e-6])
    t = np.arange(1, 601) * 0.1
    target = [(float(ti), np.array([100e-6 * math.sin(2 * math.pi * ti / 20.0)])) for ti in t]

    def worst(points):
        stage, err = np.zeros(1), 0.0
        for (_, want), (_, drive) in zip(target, points, strict=True):
            stage = follow_play(stage, drive, play)
            err = max(err, float(abs(stage - want)[0]))
        return err
    plain, led = worst(target), worst(compensate_backlash(target, play))
    print(f'stage error: plain {plain * 1e6:.2f} µm, with the lead {led * 1e6:.3f} µm')
    assert plain == pytest.approx(1e-6, rel=0.05)
    assert led < 0.1e-6
    assert compensate_backlash(target, np.zeros(1)) is target


PLAY = np.array([2e-6] * 3 + [0.0] * 3)


def true_drift(true, stage, drive0, drive) -> float:
    """The true TCP's largest distance from its start [m] while the robot interpolates its
    drives linearly from ``drive0`` through the timed ``drive`` points, the stages (from
    ``stage``) behind the play ``PLAY``."""
    t = np.array([0.0] + [ti for ti, _ in drive])
    D = np.vstack([drive0] + [qi for _, qi in drive])
    stage = np.array(stage, dtype=float)
    p0, err = true.tcp_position(stage), 0.0
    for k, tk in enumerate(np.arange(0.0, t[-1], 0.002)):
        stage = follow_play(stage, np.array([np.interp(tk, t, D[:, j]) for j in range(6)]),
                            PLAY)
        if k % 25 == 0:
            err = max(err, float(np.linalg.norm(true.tcp_position(stage) - p0)))
    return err


def test_validation_from_a_wrong_estimate_of_the_stages_unless_the_play_is_taken_up(models):
    """The stages sit somewhere in their play when the validation starts; started from an
    estimate that is 0.8 µm off per stage (the dead band followed through sampled
    joint_states), a perfect model's true TCP leaves its start by about that; with the play
    taken up first (take_up_play), by no more than from a known start (< 0.1 µm)."""
    _, true = models
    drive0 = true.inverse_position(true.tcp_position(np.zeros(6)), np.zeros(6))
    traj = sinusoid_trajectory(true, drive0, PAPER_RANGES, 120.0)
    stage = drive0.copy()
    stage[:3] += 0.8e-6 * np.array([1.0, -1.0, 1.0])       # the truth, unknown to the node
    estimated = compensate_backlash(traj, PLAY)               # targets from the estimate
    off = true_drift(true, stage, drive0, estimated)
    take, q0 = take_up_play(drive0, traj, PLAY)
    assert np.all(np.abs(take - drive0)[:3] == pytest.approx(2e-6))
    settled = follow_play(follow_play(stage, drive0, PLAY), take, PLAY)
    np.testing.assert_allclose(settled, q0, atol=1e-12)      # the stages now where it says
    after = true_drift(true, settled, take, compensate_backlash(
        sinusoid_trajectory(true, q0, PAPER_RANGES, 120.0), PLAY))
    print(f'true TCP drift with the true model from a stage estimate 0.8 µm off: '
          f'{off * 1e6:.3f} µm; with the play taken up first: {after * 1e6:.3f} µm')
    assert off > 0.5e-6
    assert after < 0.1e-6


def test_validation_through_the_robots_tracking_starts_where_the_stages_are(models):
    """The same through the simulated robot's own tracking (its lag and set-point gain), a
    60 s validation with the true model from stages 0.8 µm off the node's estimate: without
    the take-up the true TCP leaves its start by more than 1 µm; with the play taken up along
    the first motion by no more than the robot's tracking alone costs at the reversals
    (0.26 µm measured); the drive a play against the first motion instead, the run
    crossed the play in its first 0.05 s and the tracking overshot it (0.46 µm)."""
    _, true = models
    q = true.inverse_position(true.tcp_position(np.zeros(6)), np.zeros(6))

    def drift(take_up: bool) -> float:
        robot = sim_robot(q)
        robot.stage[:3] += 0.8e-6 * np.array([1.0, -1.0, 1.0])
        q0 = robot.read()[0]                              # the estimate: the drive
        if take_up:
            plan = sinusoid_trajectory(true, q0, PAPER_RANGES, 60.0)
            take, q0 = take_up_play(robot.read()[0], plan, PLAY)
            play(robot, [(1.0, take)], hold=0.5)
            np.testing.assert_allclose(robot.true_positions()[:3], q0[:3], atol=2e-9)
        p0 = true.tcp_position(robot.true_positions())
        run = play(robot, compensate_backlash(sinusoid_trajectory(true, q0, PAPER_RANGES,
                                                                  60.0), PLAY))
        return max(float(np.linalg.norm(true.tcp_position(s) - p0)) for _, s in run[::5])
    off, taken = drift(False), drift(True)
    print(f'true TCP drift through the robot\'s tracking, true model, stages 0.8 µm off the '
          f'estimate: {off * 1e6:.3f} µm; play taken up first: {taken * 1e6:.3f} µm')
    assert off > 1e-6
    assert taken < 0.35e-6


def test_validation_motion_between_its_points_behind_the_play(models):
    """The robot interpolates the validation motion linearly between its points, its stages
    behind 2 µm of play: with a perfect model (the true one) the true TCP stays within
    0.1 µm of its start at the default spacing of the points (0.04 µm measured), while
    0.25 s apart the reversals alone throw it ≈ 1 µm off."""
    _, true = models
    q0 = true.inverse_position(true.tcp_position(np.zeros(6)), np.zeros(6))

    def worst(dt=None):
        kw = {} if dt is None else {'dt': dt}
        drive = compensate_backlash(sinusoid_trajectory(true, q0, PAPER_RANGES, 120.0, **kw),
                                    PLAY)
        return true_drift(true, q0, q0, drive)
    fine, coarse = worst(), worst(0.25)
    print(f'true TCP drift with the true model: {fine * 1e6:.3f} µm at the default spacing, '
          f'{coarse * 1e6:.3f} µm at 0.25 s')
    assert fine < 0.1e-6
    assert coarse > 0.5e-6
