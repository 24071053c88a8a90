"""Auto-stigmation (autofocus_node.stigmation.StigmationJob), closed on two columns.

One is written here, apart from the simulator (tests/helpers/discs.py's frames, a lens with
play, a hidden astigmatism that the stigmators add to, optionally a spot wider than the
nominal); the other is the simulated column, judged by its truth (the residual astigmatism,
the best focus). Also the job's refusals and its return on failure or cancel, and the command
gate's stigmator check.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.discs import BEST, DOF, PX, THETA, Discs

from autofocus_node.job import Admit, Command, CommandGate
from autofocus_node.laws import FocusContext, Sample
from autofocus_node.sharpness import sharpness
from autofocus_node.stigmation import StigmationJob
from sem_core.optics import depth_of_field_of_pixel
from sem_experiments.focus_sim import column, run_stigmation

CTX = FocusContext(DOF, 3e-3, 50e-3, pixel_size=PX, semi_angle=THETA)


class PlayColumn:
    """Discs seen through a lens with ``play`` [m] (the focal plane lags the command by half
    of it, on the side it came from) and a hidden astigmatism plus the stigmators [m]."""

    def __init__(self, astig, scale=1.0, play=5e-6, seed=3):
        self.discs = Discs(n=128, seed=seed, scale=scale)
        self.astig = np.array(astig, dtype=float)
        self.stig = np.zeros(2)
        self.play = play
        self.lens = self.cmd = BEST
        self.frames = 0

    def command(self, cmd: Command) -> None:
        half = self.play / 2
        if cmd.wd > self.lens + half:
            self.lens = cmd.wd - half
        elif cmd.wd < self.lens - half:
            self.lens = cmd.wd + half
        if cmd.stigmator is not None:
            self.stig = np.array(cmd.stigmator, dtype=float)

    def residual(self) -> np.ndarray:
        return self.astig + self.stig

    def frame(self) -> np.ndarray:
        self.frames += 1
        return self.discs.frame(self.lens, tuple(self.residual()))


def close(col: PlayColumn, start_wd: float, **job_args) -> StigmationJob:
    col.command(Command(start_wd - 30e-6))            # the start approached from below
    col.command(Command(start_wd))
    job = StigmationJob(CTX, start_wd, tuple(col.stig), 0.0, **job_args)
    img = col.frame()
    cmd = job.begin(Sample(start_wd, sharpness(img), None, img))
    while cmd is not None:
        col.command(cmd)
        img = col.frame()
        cmd = job.on_sample(Sample(cmd.wd, sharpness(img), None, img), 0.0)
        assert col.frames < 40, 'the job did not end'
    return job


@pytest.mark.parametrize('astig,start', [((1.5, -1.0), 0.3), ((0.0, 2.0), -0.5),
                                         ((-2.0, 0.5), 0.0)])
def test_stigmation_cancels_the_astigmatism_of_an_independent_column(astig, start):
    """An astigmatism of 1.8-2.1 DOF (focal difference), the start within half a DOF of
    focus, 5 µm of lens play (a quarter DOF): converged in 6 frames (the start and pair 1's
    lower frame, pair 2 about its focus, the check pair ending at focus), the residual
    astigmatism at most 10 % of the start's, the lens within DOF/8 of focus. Measured:
    residuals 3.1, 2.2 and 2.7 %, the lens 0.03-0.05 DOF below focus."""
    col = PlayColumn(np.array(astig) * DOF)
    a0 = float(np.linalg.norm(col.residual()))
    job = close(col, BEST + start * DOF)
    left = float(np.linalg.norm(col.residual()))
    print(f'astigmatism {astig} DOF from {start:+.1f} DOF: {job.status}, {job.frames} frames, '
          f'{job.pairs} pairs, residual {left / a0:.3f} of the start, gain {job.gain:.2f}, '
          f'lens {(col.lens - BEST) / DOF:+.3f} DOF')
    assert job.status == 'converged'
    assert left <= 0.1 * a0
    assert abs(col.lens - BEST) <= DOF / 8
    assert job.frames <= 6


def test_stigmation_measures_the_gain_of_a_wider_spot():
    """A spot 1.3× wider than the nominal reads every astigmatism up to 1.69× too large:
    pair 2's correction overshoots, the first check finds the rest, and the secant of the
    two measures a gain above 1 and cancels it. Measured: 8 frames (a second check), gain
    1.34 then 1.13, residual 3.6 % of the start, the lens 0.19 DOF below focus (the pairs'
    focus assumes the nominal spot)."""
    col = PlayColumn(np.array((1.2, 0.8)) * DOF, scale=1.3)
    a0 = float(np.linalg.norm(col.residual()))
    job = close(col, BEST)
    left = float(np.linalg.norm(col.residual()))
    print(f'spot 1.3×: {job.status}, {job.frames} frames, gain {job.gain:.2f}, residual '
          f'{left / a0:.3f} of the start')
    assert job.status == 'converged'
    assert job.gain > 1.05
    assert left <= 0.1 * a0
    assert abs(col.lens - BEST) <= DOF / 4


def test_stigmation_on_the_simulated_column():
    """The simulated column (particles ×25000, its lens play of 5 µm, a 3-DOF astigmatism
    that takes the sharpness to 0.57 of the stigmated column's): converged in 6 frames, the
    truth's residual astigmatism ≤ 10 % of the start's, the lens within DOF/8 of the best
    focus."""
    sem = column('particles', 25000, seed=1)
    first = sem.acquire(512, 512, 180e-9)
    best = first.truth['best_focus_wd']
    dof = depth_of_field_of_pixel(first.state.pixel_size, best, sem.s.aperture)
    sem.set_stigmator(3.0 * dof * math.cos(1.0), 3.0 * dof * math.sin(1.0))
    run = run_stigmation(sem, best)
    print(f'{run.status}, {run.frames} frames, residual {run.residual_fraction:.3f} of the '
          f'start, lens {run.error / dof:+.3f} DOF, sharpness {run.sharpness_start:.4g} → '
          f'{run.sharpness_end:.4g}')
    assert run.status == 'converged'
    assert run.residual_fraction <= 0.1
    assert abs(run.error) <= dof / 8
    assert run.frames <= 6
    assert run.sharpness_end > 1.3 * run.sharpness_start


def test_stigmation_fails_without_texture_and_restores_the_start():
    """Frames of white noise carry no pair estimate: the job fails saying why, and its last
    command puts the working distance and the stigmators back where they were."""
    rng = np.random.default_rng(0)
    job = StigmationJob(CTX, BEST, (1e-6, -2e-6), 0.0)
    cmd = job.begin(Sample(BEST, 1.0, None, rng.normal(50, 2, (128, 128))))
    assert cmd.stigmator == (1e-6, -2e-6) and cmd.wd < BEST
    cmd = job.on_sample(Sample(cmd.wd, 1.0, None, rng.normal(50, 2, (128, 128))), 0.0)
    assert job.status.startswith('failed: no astigmatism estimate'), job.status
    assert cmd == Command(BEST, None, (1e-6, -2e-6))
    assert job.on_sample(Sample(BEST, 1.0, None, rng.normal(50, 2, (128, 128))), 0.0) is None
    assert job.finished


def test_stigmation_cancel_restores_and_bad_starts_are_refused():
    job = StigmationJob(CTX, BEST, (0.0, 0.0), 0.0)
    job.begin(Sample(BEST, 1.0, None, np.zeros((64, 64))))
    assert job.cancel() == Command(BEST, None, (0.0, 0.0)) and job.status == 'cancelled'
    for stig in ((math.nan, 0.0), (60e-6, 0.0)):
        with pytest.raises(ValueError, match='stigmators at the start'):
            StigmationJob(CTX, BEST, stig, 0.0)
    with pytest.raises(ValueError):
        StigmationJob(CTX, BEST, (0.0, 0.0), 0.0, max_pairs=2)


def test_stigmation_keeps_the_stigmators_within_their_limit():
    """An astigmatism larger than the limit allows: no command goes beyond ±limit, the job
    fails naming the stigmators it would need, and the start's come back."""
    col = PlayColumn(np.array((2.0, 0.0)) * DOF)
    limit = 1.0 * DOF
    col.command(Command(BEST))
    job = StigmationJob(CTX, BEST, (0.0, 0.0), 0.0, limit=limit)
    img = col.frame()
    cmd = job.begin(Sample(BEST, sharpness(img), None, img))
    sent = []
    while cmd is not None:
        sent.append(cmd)
        col.command(cmd)
        img = col.frame()
        cmd = job.on_sample(Sample(cmd.wd, sharpness(img), None, img), 0.0)
    print(f'limited to ±1 DOF: {job.status}')
    assert all(abs(v) <= limit for c in sent for v in c.stigmator)
    assert job.status.startswith('failed: the correction needs the stigmators at')
    assert sent[-1] == Command(BEST, None, (0.0, 0.0))


def test_the_gate_waits_for_the_commanded_stigmators():
    """A frame at the commanded WD but with other stigmators is not a sample; after the
    patience, the job is told the instrument did not apply them."""
    gate = CommandGate(1e-6, patience=2, patience_s=0.1, stigmator_tolerance=1e-9)
    gate.sent(Command(BEST, None, (1e-6, 0.0)), 1.0)
    assert gate.admit(BEST, None, 1.1, 1.1, (0.0, 0.0)) is Admit.WAIT
    assert gate.admit(BEST, None, 1.3, 1.3, (0.0, 0.0)) is Admit.REFUSED
    assert 'did not apply the stigmators' in gate.reason
    gate.sent(Command(BEST, None, (1e-6, 0.0)), 2.0)
    assert gate.admit(BEST, None, 2.1, 2.1, (1e-6 + 1e-10, 0.0)) is Admit.SAMPLE
    gate.sent(Command(BEST, None, (1e-6, 0.0)), 3.0)
    assert gate.admit(BEST, None, 3.1, 3.1, None) is Admit.WAIT
