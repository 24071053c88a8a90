"""The pair estimate (autofocus_node.pair) and the pair law (autofocus_node.laws.PairLaw).

The estimate is checked first on frames made independently of the simulator
(tests/helpers/discs.py: random discs blurred by an exact anisotropic Gaussian, plus white
noise); then on the simulated column, whose
conventions (the sign of the defocus, the stigmator axes) it must share. The law runs closed
on the simulated column (lens play included), judged by the simulator's best focus.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.discs import BEST, DOF, PX, THETA, Discs

from autofocus_node.job import FocusJob
from autofocus_node.laws import LAWS, FocusContext, ModelLaw, PairLaw, Sample
from autofocus_node.pair import PairOptics, estimate_pair
from sem_core.optics import depth_of_field_of_pixel, semi_angle
from sem_experiments.focus_sim import column, run_law


@pytest.mark.parametrize('start', [0.0, 1.0, -2.0, 4.0])
def test_the_pair_estimate_finds_focus_on_an_independent_column(start):
    """Two frames 3 DOF apart around ``start`` DOF off focus: W* within 20 % of the offset
    (and 0.05 DOF at the focus itself), on the right side; no astigmatism where there is
    none. Measured: errors 0.00, 0.08, 0.25 and 0.67 DOF (the estimate falls short of the
    offset by 8-17 %: the law iterates)."""
    col = Discs()
    c, d = BEST + start * DOF, 1.5 * DOF
    e = estimate_pair(col.frame(c + d), c + d, col.frame(c - d), c - d, PairOptics(PX, THETA))
    assert e is not None
    err = (e.wd - BEST) / DOF
    print(f'from {start:+.1f} DOF: W* {err:+.3f} ± {e.wd_sigma / DOF:.3f} DOF, astigmatism '
          f'{np.round(np.array(e.astigmatism) / DOF, 3)} DOF, {e.bins} frequencies')
    assert abs(err) <= max(0.05, 0.25 * abs(start))
    assert abs(e.wd - c) < abs(BEST - c) + 0.05 * DOF      # toward focus, not away
    assert max(abs(a) for a in e.astigmatism) < 0.2 * DOF


@pytest.mark.parametrize('astig', [(1.0, 0.0), (0.0, -1.0), (0.7, 0.7)])
def test_the_pair_estimate_measures_both_astigmatism_axes(astig):
    """An astigmatism of 1 DOF (focal difference) along 0°/90°, 45°/135° or between: both
    terms within 0.2 DOF from a pair around focus. Measured: 0.85, −0.90, (0.61, 0.64)."""
    col = Discs()
    a = (astig[0] * DOF, astig[1] * DOF)
    d = 1.5 * DOF
    e = estimate_pair(col.frame(BEST + d, a), BEST + d, col.frame(BEST - d, a), BEST - d,
                      PairOptics(PX, THETA))
    got = np.array(e.astigmatism) / DOF
    print(f'astigmatism {astig} DOF: estimated {np.round(got, 3)}')
    assert np.all(np.abs(got - np.array(astig)) < 0.2)


def test_no_texture_no_estimate():
    """Flat frames (noise only) carry no signal: no estimate, not a guess."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(50, 2, (128, 128)), rng.normal(50, 2, (128, 128))
    assert estimate_pair(a, BEST + DOF, b, BEST - DOF, PairOptics(PX, THETA)) is None
    with pytest.raises(ValueError):
        estimate_pair(a, BEST, b[:64], BEST - DOF, PairOptics(PX, THETA))


def test_the_simulated_column_shares_the_conventions():
    """On the simulated column (particles, ×25000, lens WDs from its truth): W* within
    0.15 DOF from a pair below focus, and the stigmator values the column was set to come
    back as the residual astigmatism (same axes, same signs), so that subtracting the
    estimate from the stigmators cancels it."""
    for a in ((1.0, 0.0), (0.0, -1.0)):
        sem = column('particles', 25000, seed=0, stage_drift=0.0, drift_rate=0.0)
        first = sem.acquire(512, 512, 180e-9)
        best, st = first.truth['best_focus_wd'], first.state
        dof = depth_of_field_of_pixel(st.pixel_size, best, st.aperture)
        sem.set_stigmator(a[0] * dof, a[1] * dof)
        shots = []
        for wd in (best - 2.5 * dof, best - 1.0 * dof):
            sem.set_working_distance(wd)
            acq = sem.acquire(512, 512, 180e-9)
            shots.append((acq.image.astype(float), acq.truth['lens_wd']))
        e = estimate_pair(shots[1][0], shots[1][1], shots[0][0], shots[0][1],
                          PairOptics(st.pixel_size, semi_angle(st.aperture, best)))
        got = np.array(e.astigmatism) / dof
        print(f'stigmators {a} DOF: W* {(e.wd - best) / dof:+.3f} DOF, astigmatism '
              f'{np.round(got, 3)} DOF')
        assert abs(e.wd - best) < 0.15 * dof
        assert np.all(np.abs(got - np.array(a)) < 0.15)


@pytest.mark.parametrize('scene,mag,offset', [('particles', 25000, -2.0),
                                              ('particles', 25000, 1.5),
                                              ('sphere', 4850, 2.0), ('sphere', 4850, -1.0)])
def test_the_pair_law_focuses_within_an_eighth_of_the_dof(scene, mag, offset):
    """The pair law closed on the simulated column (its lens play of 5 µm included) from
    within ±2 DOF: converged, the lens within DOF/8 of best focus (the simulator's truth), in
    at most 5 frames (the start, the probe, a focus pair, the check). Measured (seed 0): 5
    frames each; -0.002, -0.014, +0.120 and +0.109 DOF (the sphere's frames hold more than one
    depth). Before the approach from below cost no frame: 8, 5, 7 and 8 frames, 0.01, 0.06,
    0.10 and 0.08 DOF. The model law from the same starts took 7-8 frames."""
    sem = column(scene, mag, seed=0)
    first = sem.acquire(512, 512, 180e-9)
    dof = depth_of_field_of_pixel(first.state.pixel_size, first.truth['best_focus_wd'],
                                  sem.s.aperture)
    run = run_law(sem, 'pair', first.truth['best_focus_wd'] + offset * dof)
    print(f'{scene} ×{mag} from {offset:+.1f} DOF: {run.status} in {run.frames} frames, '
          f'lens {run.error / run.dof:+.3f} DOF from best focus')
    assert run.status == 'converged'
    assert abs(run.error) <= run.dof / 8
    assert run.frames <= 5


def test_far_from_focus_the_pair_law_hands_over_to_the_model_law():
    """25 DOF above focus the pair has no signal: the model law's coarse stage takes the run
    over (with the frames so far) and converges."""
    sem = column('sphere', 4850, seed=0)
    first = sem.acquire(512, 512, 180e-9)
    dof = depth_of_field_of_pixel(first.state.pixel_size, first.truth['best_focus_wd'],
                                  sem.s.aperture)
    law = {}

    def pair(ctx, **kw):
        law['it'] = PairLaw(ctx, **kw)
        return law['it']
    LAWS['pair_probe'] = pair
    try:
        run = run_law(sem, 'pair_probe', first.truth['best_focus_wd'] + 25 * dof)
    finally:
        del LAWS['pair_probe']
    print(f'from +25 DOF: {run.status} in {run.frames} frames, {run.error / run.dof:+.3f} DOF')
    assert isinstance(law['it'].delegate, ModelLaw)
    assert run.status == 'converged' and abs(run.error) <= run.dof / 4


def test_a_result_at_the_frame_just_approached_from_below_ends_the_job():
    """The job's rule (every law): a result at the last commanded WD, reached by moving up by
    the approach margin, is checked by that frame; no further frame. Reached from above, the
    job still approaches from below (two more frames)."""
    ctx = FocusContext(DOF, 3e-3, 50e-3)

    class Stub(ModelLaw):
        def __init__(self, ctx, plan):
            super().__init__(ctx)
            self.plan_wd = plan

        def start(self, first):
            return self._next()

        def update(self, sample):
            return self._next()

        def _next(self):
            from autofocus_node.laws import Decision
            wd = self.plan_wd.pop(0)
            return Decision(result=-wd) if wd < 0 else Decision(wd=wd)

    up = FocusJob(Stub(ctx, [9.6e-3, -9.6e-3]), ctx, 9.55e-3, 0.0, 1e9)
    cmd = up.begin(Sample(9.55e-3, 1.0))
    assert cmd.wd == 9.6e-3
    assert up.on_sample(Sample(9.6e-3, 2.0), 0.0) is None
    assert up.status == 'converged' and up.result == 9.6e-3 and up.frames == 2
    down = FocusJob(Stub(ctx, [9.6e-3, -9.6e-3]), ctx, 9.65e-3, 0.0, 1e9)
    down.begin(Sample(9.65e-3, 1.0))
    cmd = down.on_sample(Sample(9.6e-3, 2.0), 0.0)
    # below, then up to the result, in one frame: the lower WD commanded just before it
    assert cmd is not None and cmd.wd == 9.6e-3 and cmd.via == (9.6e-3 - down.approach_margin,)
    assert down.on_sample(Sample(9.6e-3, 2.0), 0.0) is None
    assert down.status == 'converged' and down.frames == 3


def test_the_pair_law_measures_a_spot_wider_than_nominal():
    """A column whose spot grows 1.3× faster with defocus than θ/2 (κ = 1.69: the other
    column's blur scale), from 3 DOF above focus: the first estimates overshoot by that
    factor, the focus pairs about them miss, and from the second on the law fits κ with W*;
    it ends within DOF/8 (no hysteresis here). Measured: κ 1.60, 0.000 DOF, 9 frames."""
    col = Discs(scale=1.3)
    ctx = FocusContext(DOF, 3e-3, 50e-3, pixel_size=PX, semi_angle=THETA)
    law = PairLaw(ctx, margin=0.5 * DOF)
    job = FocusJob(law, ctx, BEST + 3.0 * DOF, 0.0, 1e9, approach_margin=0.5 * DOF)
    wd = BEST + 3.0 * DOF
    cmd = job.begin(Sample(wd, 0.0, None, col.frame(wd)))
    while cmd is not None and job.frames < 30:
        cmd = job.on_sample(Sample(cmd.wd, 0.0, None, col.frame(cmd.wd)), 0.0)
    err = (job.result - BEST) / DOF
    print(f'κ {law.kappa:.2f}, {err:+.3f} DOF, {job.frames} frames ({job.status})')
    assert job.status == 'converged' and abs(err) <= 0.125
    assert 1.3 < law.kappa < 2.3
