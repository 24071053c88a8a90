"""Run autofocus jobs against the simulated SEM column directly, without ROS.

Used by the autofocus tests and benchmarks/autofocus.py (and so not a test helper): the same
laws and job as the node, closed on the same simulator, on a virtual clock (so a run of 60
frames takes a second).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autofocus_node.depth import TopographySweep
from autofocus_node.job import Command, FocusJob
from autofocus_node.laws import LAWS, AdamLaw, FocusContext, Sample, tracking_peak
from autofocus_node.sharpness import crop, sharpness
from autofocus_node.stigmation import StigmationJob
from sem_camera_node.backends.sim import SimBackend, SimSettings, VirtualClock
from sem_core.optics import depth_of_field, depth_of_field_of_pixel, semi_angle
from sem_core.paths import shipped


def column(scene: str, magnification: float, seed: int = 0, scenes_dir: Path | None = None,
           **settings) -> SimBackend:
    path = (scenes_dir or shipped('config/scenes', 'sem_camera_node')) / f'{scene}.yaml'
    return SimBackend(SimSettings(path, magnification=magnification, seed=seed, **settings),
                      VirtualClock())


@dataclass
class Run:
    law: str
    status: str
    frames: int
    result: float | None
    lens_wd: float
    best_focus: float
    dof: float
    seconds: float           # scan time of all frames (simulated)
    samples: list

    @property
    def error(self) -> float:
        """Where the lens focuses minus where it should (m)."""
        return self.lens_wd - self.best_focus


def _start(sem: SimBackend, start_wd: float, size: int, dwell: float, wd_min: float,
           wd_max: float):
    """The column at ``start_wd``: its first frame, the DOF and the jobs' context there."""
    sem.set_working_distance(start_wd)
    first = sem.acquire(size, size, dwell)
    dof = depth_of_field(sem.s.aperture, start_wd, first.state.magnification, size,
                         sem.s.screen_width)
    ctx = FocusContext(dof, wd_min, wd_max, sem.s.focus_scale,
                       pixel_size=first.state.pixel_size,
                       semi_angle=semi_angle(sem.s.aperture, start_wd))
    return first, dof, ctx


def run_law(sem: SimBackend, law: str, start_wd: float, roi=None, size: int = 512,
            dwell: float = 180e-9, measure: str = 'normalized_variance', wd_min=3e-3,
            wd_max=50e-3, timeout: float = 600.0, **law_args) -> Run:
    first, dof, ctx = _start(sem, start_wd, size, dwell, wd_min, wd_max)
    rule = LAWS[law](ctx, **law_args)
    job = FocusJob(rule, ctx, start_wd, sem.clock.now(), timeout)
    t0 = sem.clock.now()

    def sample(wd: float, image, step=None) -> Sample:
        return Sample(wd, sharpness(image, measure, roi), step,
                      crop(image, roi) if rule.uses_images else None)

    cmd: Command | None = job.begin(sample(start_wd, first.image))
    acq = first
    while cmd is not None:
        for wd in (*cmd.via, cmd.wd):            # in order, as the camera node applies them
            sem.set_working_distance(wd)
        acq = sem.acquire(size, size, dwell)
        cmd = job.on_sample(sample(cmd.wd, acq.image, cmd.step), sem.clock.now())
    truth = acq.truth or {}                  # the simulator always gives its truth
    return Run(law, job.status, job.frames, job.result, sem.lens_working_distance(),
               truth['best_focus_wd'], dof, sem.clock.now() - t0, job.history)


@dataclass
class StigmationRun:
    status: str
    frames: int
    pairs: int
    lens_wd: float
    best_focus: float
    dof: float
    astigmatism_start: tuple[float, float]   # the truth's residual at the start [m]
    astigmatism_end: tuple[float, float]     # … and at the job's last frame [m]
    sharpness_start: float
    sharpness_end: float
    seconds: float           # scan time of all frames (simulated)
    job: StigmationJob

    @property
    def error(self) -> float:
        return self.lens_wd - self.best_focus

    @property
    def residual_fraction(self) -> float:
        """|residual astigmatism| at the end over that at the start (truth)."""
        a0 = math.hypot(*self.astigmatism_start)
        return math.hypot(*self.astigmatism_end) / a0 if a0 > 0 else math.nan


def run_stigmation(sem: SimBackend, start_wd: float, roi=None, size: int = 512,
                   dwell: float = 180e-9, measure: str = 'normalized_variance',
                   wd_min=3e-3, wd_max=50e-3, **job_args) -> StigmationRun:
    """One ``StigmationJob`` closed on the simulated column from ``start_wd`` and its
    stigmators as they are, judged by the truth (residual astigmatism, best focus)."""
    first, dof, ctx = _start(sem, start_wd, size, dwell, wd_min, wd_max)
    t0 = sem.clock.now()
    job = StigmationJob(ctx, start_wd, sem.stigmator(), t0, **job_args)

    def sample(wd: float, image) -> Sample:
        return Sample(wd, sharpness(image, measure, roi), None, crop(image, roi))

    truth0 = first.truth or {}
    s0 = sharpness(first.image, measure, roi)
    cmd: Command | None = job.begin(sample(start_wd, first.image))
    acq = first
    while cmd is not None:
        for wd in (*cmd.via, cmd.wd):
            sem.set_working_distance(wd)
        if cmd.stigmator is not None:
            sem.set_stigmator(*cmd.stigmator)
        acq = sem.acquire(size, size, dwell)
        cmd = job.on_sample(sample(cmd.wd, acq.image), sem.clock.now())
    truth = acq.truth or {}
    return StigmationRun(job.status, job.frames, job.pairs, sem.lens_working_distance(),
                         truth['best_focus_wd'], dof,
                         (truth0['astigmatism_x'], truth0['astigmatism_y']),
                         (truth['astigmatism_x'], truth['astigmatism_y']), s0,
                         sharpness(acq.image, measure, roi), sem.clock.now() - t0, job)


def halving_astigmatism(scene: str, mag: float, size: int = 512, dwell: float = 180e-9,
                        seed: int = 0) -> float:
    """The astigmatism [DOF] (along x) that halves the stigmated column's sharpness at focus
    (normalized variance, the whole frame), by bisection up to the stigmator limit; NaN when
    the limit does not halve it."""
    sem = column(scene, mag, seed=seed, stage_drift=0.0, drift_rate=0.0, hysteresis=0.0)
    first = sem.acquire(size, size, dwell)
    assert first.truth is not None                 # the simulator always has it
    best = first.truth['best_focus_wd']
    dof = depth_of_field_of_pixel(first.state.pixel_size, best, sem.s.aperture)
    sem.set_working_distance(best)

    def ratio(a: float) -> float:
        sem.set_stigmator(min(a * dof, sem.s.stigmator_limit), 0.0)
        return sharpness(sem.acquire(size, size, dwell).image, 'normalized_variance')
    s0 = ratio(0.0)
    lo, hi = 0.0, sem.s.stigmator_limit / dof
    if ratio(hi) > 0.5 * s0:
        return math.nan
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ratio(mid) > 0.5 * s0 else (lo, mid)
    return 0.5 * (lo + hi)


def sweep(sem: SimBackend, lo: float, hi: float, step: float, window=(64, 64), size=512):
    """A topography sweep from below (lo − 30 µm first) through [lo, hi]."""
    topo = TopographySweep(lo, hi, step, window)
    sem.set_working_distance(lo - 30e-6)
    while (wd := topo.next_wd()) is not None:
        sem.set_working_distance(wd)
        topo.add(wd, sem.acquire(size, size, 180e-9).image)
    px = sem.acquire(size, size, 180e-9).state.pixel_size
    return topo, px


def track_still(sem: SimBackend, frames: int, offset: float = 0.0, pull: float = 0.0,
                roi=(88, 88, 80, 80)):
    """Dithered Adam tracking as the calibration experiment runs it (256², 7.5 µs, Brenner in
    ``roi``, α 0.1 DOF, probes ±0.5 DOF) of what the column shows, from ``offset`` DOF off
    best focus, for ``frames`` + 1 frames after the first; after each step the estimate is
    pulled by ``pull`` onto the 20-sample fit (``AdamLaw.recentre``). Returns (the law, the
    best focus, the DOF)."""
    first = sem.acquire(256, 256, 7.5e-6)
    best = (first.truth or {})['best_focus_wd']
    dof = 4 * first.state.pixel_size * best / sem.s.aperture
    law = AdamLaw(FocusContext(dof, 3e-3, 50e-3, sem.s.focus_scale), converge=False,
                  dither=0.5 * dof, alpha=0.1 * dof)
    wd = best + offset * dof
    for n in range(frames + 1):
        sem.set_working_distance(wd)
        sample = Sample(wd, sharpness(sem.acquire(256, 256, 7.5e-6).image, 'brenner', roi))
        d = law.start(sample) if n == 0 else law.update(sample)
        if d.wd is None:                     # tracking never converges: always a next WD
            raise RuntimeError(f'tracking gave no working distance: {d}')
        wd = d.wd
        fit = tracking_peak(law.samples, 20, dof) if pull > 0 else None
        if fit is not None:
            law.recentre(fit, pull)
    return law, best, dof


@dataclass
class FocusCurve:
    """A noise-free sharpness curve of a still scene against the defocus from best focus."""

    offsets: np.ndarray        # m from the truth's best focus
    values: np.ndarray
    dof: float                 # m

    def largest_step(self) -> tuple[int, float, float, float]:
        """The interval whose step departs most from what the curve's own slope gives
        (the mean of its two neighbouring steps): (index, excess, step, slope's step), the
        last three as fractions of the value at the interval's start."""
        d = np.diff(self.values)
        slope = np.empty_like(d)
        slope[1:-1] = (d[:-2] + d[2:]) / 2
        slope[0], slope[-1] = d[1], d[-2]
        base = self.values[:-1]
        excess = np.abs(d - slope) / base
        i = int(np.argmax(excess))
        return i, float(excess[i]), float(d[i] / base[i]), float(slope[i] / base[i])


def focus_curve(scene: str, magnification: float, size: int, dwell: float, roi,
                span_dof: float = 3.0, samples: int = 301,
                measure: str = 'normalized_variance') -> FocusCurve:
    """``measure`` in ``roi`` over ±``span_dof`` DOF about the truth's best focus, rendered
    without noise, drift, scan jitter or lens play (16-bit frames)."""
    sem = column(scene, magnification, drift_rate=0.0, stage_drift=0.0, hysteresis=0.0,
                 scan_jitter=0.0, noise=False, bits=16)
    first = sem.acquire(size, size, dwell)
    assert first.truth is not None                 # the simulator always has it
    best = first.truth['best_focus_wd']
    dof = depth_of_field_of_pixel(first.state.pixel_size, best, sem.s.aperture)
    offsets = np.linspace(-span_dof, span_dof, samples) * dof
    values = []
    for off in offsets:
        sem.set_working_distance(best + off)
        values.append(sharpness(sem.acquire(size, size, dwell).image, measure, roi))
    return FocusCurve(offsets, np.array(values), dof)
