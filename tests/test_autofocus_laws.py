"""Focus measures, focus laws and depth from focus on the simulated column (no ROS).

The simulator's truth (best_focus_wd, the lens' real focal plane) is read by the tests only;
the laws see nothing but the commanded working distance and the image.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from autofocus_node.depth import levels
from autofocus_node.job import Admit, Command, CommandGate, FocusJob, RunLimits
from autofocus_node.laws import AdamLaw, FocusContext, Sample, tracking_peak
from autofocus_node.sharpness import MEASURES, RoiError, sharpness
from sem_experiments.focus_sim import column, run_law, sweep, track_still

ROOT = Path(__file__).resolve().parents[1]
TEST_SCENES = ROOT / 'tests' / 'data' / 'scenes'
START = {'servo': 15.0, 'search': 15.0, 'model': 15.0, 'adam': 1.5}   # DOF from focus


def particles(seed=0, **kw):
    return column('particles', 9000.0, seed=seed, **kw)


@pytest.mark.parametrize('law', ['servo', 'search', 'model', 'adam'])
@pytest.mark.parametrize('side', [-1, 1])
def test_law_converges_from_either_side(law, side):
    sem = particles(seed=3 + side)
    first = sem.acquire(512, 512, 180e-9)
    best = first.truth['best_focus_wd']
    dof = 4 * first.state.pixel_size * best / sem.s.aperture
    run = run_law(sem, law, best + side * START[law] * dof)
    print(f'{law} from {side * START[law]:+.1f} DOF: {run.status}, {run.frames} frames, '
          f'lens {run.error * 1e6:+.2f} µm from best focus (DOF/4 = {dof / 4 * 1e6:.2f} µm)')
    assert run.status == 'converged'
    assert abs(run.error) <= dof / 4


@pytest.mark.parametrize('law', ['servo', 'search', 'model', 'adam'])
def test_flat_textureless_frame_fails(law):
    sem = column('flat', 9000.0, scenes_dir=TEST_SCENES)
    run = run_law(sem, law, 9.6e-3, max_frames=60) if law in ('servo', 'adam', 'model') \
        else run_law(sem, law, 9.6e-3)
    print(f'{law}: {run.status} after {run.frames} frames')
    assert run.status.startswith('failed: ')
    assert sem.working_distance() == pytest.approx(9.6e-3)        # back at the start


def test_final_approach_is_from_below_and_limits_hold():
    sem = particles(seed=5)
    best = sem.acquire(256, 256, 180e-9).truth['best_focus_wd']
    run = run_law(sem, 'model', best + 12 * 24e-6, size=256)
    wds = [x.wd for x in run.samples]
    assert run.status == 'converged'
    assert wds[-1] == pytest.approx(run.result)
    assert wds[-2] < wds[-1]                     # the last move to the result went up
    run = run_law(particles(), 'search', 9.6e-3, size=128, wd_min=9.5e-3, wd_max=9.7e-3)
    assert all(9.5e-3 <= x.wd <= 9.7e-3 for x in run.samples)


def test_cancel_and_timeout_return_to_the_start():
    ctx = FocusContext(25e-6, 3e-3, 50e-3)
    job = FocusJob(AdamLaw(ctx), ctx, start_wd=9.7e-3, t_start=0.0, timeout=1.0,
                   max_step=30e-6)
    cmd = job.begin(Sample(9.7e-3, 1.0))
    cmd = job.on_sample(Sample(cmd.wd, 1.1), 0.1)
    assert job.cancel().wd == 9.7e-3 and job.status == 'cancelled'
    job = FocusJob(AdamLaw(ctx), ctx, 9.7e-3, 0.0, timeout=1.0, max_step=30e-6)
    cmd = job.begin(Sample(9.7e-3, 1.0))
    cmd = job.on_sample(Sample(cmd.wd, 1.2), 2.0)
    assert cmd.wd == 9.7e-3 and job.status.startswith('failed: timeout')
    job = FocusJob(LAW_BIG_JUMP(ctx), ctx, 9.7e-3, 0.0, max_step=30e-6)
    assert abs(job.begin(Sample(9.7e-3, 1.0)).wd - 9.7e-3) <= 30e-6 + 1e-15


def test_the_gate_admits_frames_scanned_at_the_command_and_refuses_an_ignored_one():
    gate = CommandGate(tolerance=1e-6, patience=3, patience_s=0.5)
    assert gate.admit(9.6e-3, None, 0.0) is Admit.SAMPLE          # nothing commanded yet
    gate.sent(Command(9.7e-3), t=10.0)
    assert gate.admit(9.7e-3, None, 9.9) is Admit.SAMPLE          # its state shows the command
    gate.sent(Command(9.8e-3), t=11.0)
    assert gate.admit(9.7e-3, None, 10.95) is Admit.WAIT          # started before it was sent
    assert gate.admit(9.8e-3 + 0.4e-6, None, 11.05) is Admit.SAMPLE   # the instrument rounds
    gate.sent(Command(9.9e-3), t=12.0)
    for k in range(2):
        assert gate.admit(9.8e-3, None, 12.1 + k) is Admit.WAIT   # scanned after, not applied
    assert gate.admit(9.8e-3, None, 12.2, now=12.3) is Admit.WAIT  # three, but 0.3 s only
    assert gate.admit(9.8e-3, None, 14.1) is Admit.REFUSED
    assert 'did not apply the working distance 9.9000 mm' in gate.reason
    gate.sent(Command(9.6e-3, step=1263), t=20.0)                 # a step of another map
    for _ in range(3):
        verdict = gate.admit(31e-3, 1263.0, 20.5)
    assert verdict is Admit.REFUSED and 'set use_focus_steps false' in gate.reason


def test_run_limits_count_every_frame_and_expire_without_frames():
    lim = RunLimits(t_start=100.0, timeout=5.0, max_frames=3)
    assert [lim.frame(100.0 + k * 0.1) for k in range(3)] == [None] * 3
    assert lim.frame(100.4).startswith('frame budget spent: 3 frames')
    lim = RunLimits(t_start=100.0, timeout=5.0, max_frames=100)
    lim.frame(100.5)
    assert lim.expired(104.0) is None
    assert lim.expired(105.6) == 'timeout after 5 s (frames: 1; none for the last 5.1 s)'


def test_the_time_out_starts_with_the_clock():
    """A job called before the first /clock (ROS time 0) is timed from the clock's first
    reading, not from 0 (CI: 'timeout after 120 s (frames: 0; none for the last 1798067742.3
    s)' the moment the simulated clock started at its epoch); a clock that starts again
    restarts the time-out."""
    epoch = 1.798e9
    lim = RunLimits(t_start=0.0, timeout=5.0, max_frames=100)
    assert lim.expired(0.0) is None
    assert lim.expired(epoch) is None
    assert lim.frame(epoch + 4.0) is None
    assert lim.expired(epoch + 5.1).startswith('timeout after 5 s (frames: 1')
    lim = RunLimits(t_start=epoch, timeout=5.0, max_frames=100)
    assert lim.frame(10.0) is None and lim.expired(14.0) is None
    assert lim.expired(15.5).startswith('timeout after 5 s')


def LAW_BIG_JUMP(ctx):
    from autofocus_node.laws import Decision, FocusLaw

    class Jump(FocusLaw):
        def start(self, first):
            return Decision(wd=first.wd - 5e-3)
    return Jump(ctx)


def test_every_measure_peaks_at_focus_and_rejects_bad_rois():
    sem = particles(seed=1, hysteresis=0.0)
    best = sem.acquire(256, 256, 360e-9).truth['best_focus_wd']
    dof = 4 * sem.acquire(256, 256, 360e-9).state.pixel_size * best / sem.s.aperture
    offsets = np.array([-6, -3, -1, 0, 1, 3, 6]) * dof
    frames = []
    for off in offsets:
        sem.set_working_distance(best + off)
        frames.append(sem.acquire(256, 256, 360e-9).image)
    for name in MEASURES:
        values = [sharpness(f, name) for f in frames]
        assert int(np.argmax(values)) in (2, 3, 4), (name, values)
        assert max(values) > 1.2 * min(values[0], values[-1]), (name, values)
    assert sharpness(frames[3], roi=[10, 10, 50, 50]) > 0
    for roi in ([0, 0, 300, 10], [-1, 0, 10, 10], [0, 0, 2, 2], [1, 2, 3]):
        with pytest.raises(RoiError):
            sharpness(frames[3], roi=roi)


def test_topography_finds_the_step_depths():
    """Scene (c) at ×3800: steps 515.3, 503.5 and 454.7 µm below the top surface."""
    sem = column('steps', 3800.0, hysteresis=5e-6)
    dof = 4 * 0.29 / (3800 * 512) * 9.6e-3 / 100e-6
    topo, px = sweep(sem, 9.05e-3, 9.65e-3, dof / 6, window=(32, 32))
    result = topo.result(dof, px)
    heights = result.step_heights()
    print('levels', [round(lv.depth * 1e6, 1) for lv in result.levels], 'windows',
          [lv.windows for lv in result.levels], 'heights µm', [round(h * 1e6, 2) for h in heights])
    want = sorted([454.7e-6, 503.5e-6, 515.3e-6])
    assert len(heights) == 3
    for got, true in zip(heights, want, strict=True):
        assert abs(got - true) < 5e-6


def test_orientation_of_an_inclined_surface():
    for degrees in (27.13, 45.19):
        angle = math.radians(degrees)
        sem = column('inclined', 5300.0, hysteresis=5e-6,
                     scene_args={'inclination': repr(angle)})
        px = 0.29 / (5300 * 512)
        dof = 4 * px * 9.6e-3 / 100e-6
        span = 256 * px * math.tan(angle) + 2 * dof
        topo, px = sweep(sem, 9.6e-3 - span, 9.6e-3 + span, dof / 6)
        plane = topo.result(dof, px).plane
        print(f'{degrees}°: measured {math.degrees(plane.inclination):.3f}°, '
              f'plane rmse {plane.rmse * 1e6:.2f} µm')
        assert abs(math.degrees(plane.inclination) - degrees) < 0.75   # measured 0.4-0.6


def test_levels_are_the_modes_of_the_depths():
    lv = levels(np.array([1.0, 1.01, 1.02, 2.0, 2.02, 5.0]), bandwidth=0.05)
    assert [round(x.depth, 2) for x in lv] == [1.01, 2.01]


def test_tracking_peak_is_less_noisy_than_the_tracking_estimate():
    """Dithered Adam tracking of the still sphere (×4000, 256², Brenner in an ROI): the peak
    of the parabola through the last 10 samples scatters far less than ξ, about the same
    mean; flat, rising or too few samples give no peak."""
    sem = column('sphere', 4000.0, seed=5)
    first = sem.acquire(256, 256, 7.5e-6)
    best = first.truth['best_focus_wd']
    dof = 4 * first.state.pixel_size * best / sem.s.aperture
    ctx = FocusContext(dof, 3e-3, 50e-3, sem.s.focus_scale)
    law = AdamLaw(ctx, converge=False, dither=0.3 * dof, alpha=0.1 * dof)
    roi = (88, 88, 80, 80)
    d = law.start(Sample(best, sharpness(first.image, 'brenner', roi)))
    xi, fit = [], []
    for k in range(70):
        sem.set_working_distance(d.wd)
        wd = d.wd
        d = law.update(Sample(wd, sharpness(sem.acquire(256, 256, 7.5e-6).image, 'brenner',
                                            roi)))
        if k >= 20:
            xi.append(law.estimate)
            fit.append(tracking_peak(law.samples, 10, dof))
    assert all(f is not None for f in fit)
    xi, fit = np.array(xi), np.array(fit)
    print(f'DOF {dof * 1e6:.1f} µm: ξ {np.mean(xi - best) * 1e6:+.2f} ± '
          f'{np.std(xi) * 1e6:.2f} µm, parabola {np.mean(fit - best) * 1e6:+.2f} ± '
          f'{np.std(fit) * 1e6:.2f} µm')
    assert np.std(fit) < np.std(xi) / 4
    assert abs(np.mean(fit) - np.mean(xi)) < 0.05 * dof
    flat = [Sample(best + k * 1e-6, 1.0) for k in range(10)]
    rising = [Sample(best + k * 1e-6, 1.0 + k ** 2) for k in range(10)]
    assert tracking_peak(flat, 10, dof) is None
    assert tracking_peak(rising, 10, dof) is None
    assert tracking_peak(law.samples[-2:], 10, dof) is None


@pytest.mark.slow
def test_pulling_the_estimate_onto_the_fit_removes_its_wander():
    """The 20-sample depth fit at the end of separate tracking runs of the still sphere
    (each its own noise seed and start within ±0.2 DOF): Adam alone lets the probes follow ξ's
    wander and the fit with them; pulled onto the fit after each step (AdamLaw.recentre, 0.2)
    the probes straddle the peak and the fit scatters several times less over the runs."""
    def final_fit(pull: float, k: int) -> float:
        rng = np.random.default_rng(k)
        law, best, dof = track_still(column('sphere', 4000.0, seed=300 + k, drift_rate=0.0,
                                            stage_drift=0.0),
                                     45, rng.uniform(-0.2, 0.2), pull)
        return tracking_peak(law.samples, 20, dof) - best
    plain = np.array([final_fit(0.0, k) for k in range(6)])
    pulled = np.array([final_fit(0.2, k) for k in range(6)])
    print(f'fit − best focus over 6 runs: Adam alone {plain.mean() * 1e6:+.2f} ± '
          f'{plain.std() * 1e6:.2f} µm, pulled {pulled.mean() * 1e6:+.2f} ± '
          f'{pulled.std() * 1e6:.2f} µm')
    assert pulled.std() < plain.std() / 2 and pulled.std() < 0.4e-6
    law = AdamLaw(FocusContext(1e-4, 3e-3, 50e-3), converge=False, dither=0.0)
    law.start(Sample(9.6e-3, 1.0))
    law.recentre(9.7e-3, 0.5)                  # no dither: the paper's Algorithm 1, untouched
    assert law.xi == 9.6e-3


def test_depth_approach_slows_to_the_edge_of_the_reference_dof_and_never_backs():
    """DepthApproach: the target is the near edge of the reference's DOF; the speed is the gain
    times what is left, capped, zero once within the tolerance, beyond, or on a non-finite
    estimate; non-positive or non-finite settings are refused. Closed on a delayed estimate
    (a tracker 2 s late) with a DOF/2 stand-off, a slow second pass lands within 1 µm."""
    from autofocus_node.depth_control import DepthApproach

    a = DepthApproach(9.6e-3, 26e-6, gain=0.5, max_speed=5e-6, tolerance=1e-6)
    assert a.target == pytest.approx(9.587e-3)
    assert a.speed(9.5e-3) == 5e-6                           # capped far away
    assert a.speed(9.583e-3) == pytest.approx(2e-6)          # 4 µm left × 0.5 /s
    assert a.speed(a.target - 0.5e-6) == 0.0 and a.reached(a.target - 0.5e-6)
    assert a.speed(a.target + 5e-6) == 0.0                   # beyond: never backwards
    assert a.speed(math.nan) == 0.0 and not a.reached(math.nan)
    for bad in ({'dof': 0.0}, {'gain': -1.0}, {'max_speed': math.inf},
                {'reference_depth': math.nan}):
        with pytest.raises(ValueError):
            DepthApproach(**{'reference_depth': 9.6e-3, 'dof': 26e-6, **bad})

    dt, lag = 0.1, 20                                        # 2 s of estimate delay
    z = 9.45e-3
    for k, (speed, stand_off) in enumerate(((5e-6, 13e-6), (1e-6, 1e-6))):
        law = DepthApproach(9.6e-3, 26e-6, max_speed=speed, tolerance=stand_off)
        past = [z] * lag
        while not law.reached(past[0]):
            z += law.speed(past[0]) * dt
            past = [*past[1:], z]
        left = law.target - z
        assert (left > 0) if k == 0 else (abs(left) < 1e-6), left * 1e6


def _lagging_plant(control, z0: float, lag: int = 2, period: float = 0.5,
                   noise: float = 0.2e-6, frames: int = 5000, seed: int = 0):
    """The depth control closed on a tracker whose fit lags ``lag`` frames of ``period`` s
    behind the true depth and scatters by ``noise``: (final true depth, frames)."""
    rng = np.random.default_rng(seed)
    z, past, t = z0, [z0] * lag, 0.0
    for k in range(frames):
        t += period
        control.depth(past[0] + rng.normal(0.0, noise), t)
        z += control.speed(t) * period
        past = [*past[1:], z]
        if control.done:
            return z, k + 1
    raise AssertionError(f'not done in {frames} frames: {control.phase}')


def test_depth_control_lands_within_the_tolerance_in_passes_judged_by_the_truth():
    """DepthControl: from 60 and 150 µm above the target, a fast pass stops DOF/2 short (the
    moving estimate lags 1 s: 5 µm at full speed), slow ones land the true depth within 1 µm
    of the near edge of the reference's DOF (0.66 and 0.29 µm short); already within DOF/2
    the fast pass is skipped; each still estimate is the median of the second 8 fits after a
    stop."""
    from autofocus_node.depth_control import DepthControl

    ref, dof = 9.6e-3, 26e-6
    for start in (60e-6, 150e-6):
        c = DepthControl(ref, dof)
        z, _ = _lagging_plant(c, ref - dof / 2 - start)
        assert c.phase == 'done', c.failure
        assert abs(z - c.target) < 1.5e-6, (z - c.target) * 1e6       # the truth
        assert len(c.passes) >= 2 and c.speed(1e9) == 0.0
        assert c.passes[0][1] < c.target - 1e-6                     # the fast pass stopped short
    c = DepthControl(ref, dof)
    z, _ = _lagging_plant(c, c.target - 8e-6)
    assert c.phase == 'done' and abs(z - c.target) < 1.5e-6
    assert c.approach is not None and c.approach.max_speed == pytest.approx(1e-6)  # slow only


def test_depth_control_holds_on_old_fits_and_fails_when_they_stop():
    """No new fit for ``stale`` s: speed 0 (nothing moves on old data), then on again when
    they come back; none for ``silence`` s: failed, saying so; ``timeout``: failed; cancel:
    failed; non-finite fits are ignored; bad settings refused."""
    from autofocus_node.depth_control import DepthControl

    c = DepthControl(9.6e-3, 26e-6, stale=1.5, silence=10.0)
    t = 0.0
    for _ in range(16):                            # still: the first estimate, 150 µm short
        t += 0.5
        c.depth(9.45e-3, t)
        assert c.speed(t) == 0.0
    t += 0.5
    c.depth(9.45e-3, t)
    assert c.phase == 'lower' and c.speed(t) == 5e-6
    assert c.speed(t + 1.0) == 5e-6 and c.speed(t + 2.0) == 0.0       # stale: held
    c.depth(math.nan, t + 2.0)
    assert c.speed(t + 2.1) == 0.0                                     # NaN is no fit
    c.depth(9.451e-3, t + 2.5)
    assert c.speed(t + 2.5) == 5e-6                                    # fresh again: on
    assert c.speed(t + 13.0) == 0.0 and c.phase == 'failed'
    assert 'no depth fit for 10.5 s' in c.failure
    slow = DepthControl(9.6e-3, 26e-6, timeout=5.0)
    slow.depth(9.45e-3, 0.0)
    slow.speed(0.0)
    assert slow.speed(6.0) == 0.0 and slow.phase == 'failed' and 'within 5 s' in slow.failure
    stop = DepthControl(9.6e-3, 26e-6)
    stop.cancel()
    assert stop.done and stop.failure == 'cancelled' and stop.speed(0.0) == 0.0
    for bad in ({'stale': 0.0}, {'silence': math.inf}, {'settle': 0}, {'dof': -1.0}):
        with pytest.raises(ValueError):
            DepthControl(**{'reference_depth': 9.6e-3, 'dof': 26e-6, **bad})
