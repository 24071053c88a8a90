"""Benchmark: a published peer, MAPFoSt (the ``mapfost`` package), beside our pair law.

    .venv/bin/pip install -r requirements-bench.txt      # once: mapfost and what it needs
    .venv/bin/python benchmarks/mapfost_peer.py [--quick]

MAPFoSt (Binding, Mikula and Denk, Microsc. Microanal. 2013) estimates defocus and both
astigmatism terms from two frames at a known ±defocus, by a maximum-a-posteriori fit of the
column's MTF. Run here as SBEMimage runs it: at the current working distance c, frames at
c − d and c + d (d = 1.5 DOF here, the pair law's spacing), ``mf.est_aberr`` on a centred
256 × 256 crop, a jump to c minus the estimated defocus, at most 8 iterations, stopping when
the estimate is below DOF/8; 2 frames an iteration. Its numerical aperture is a constant
calibrated against an induced defocus, as SBEMimage does: with the true semi-angle the
defocus comes back about 16× too small on this column, so the NA is searched (bisection on
its logarithm) until a frame pair 2 DOF from best focus (seed 99, not one of the runs) reads
2 DOF. Beside it, on the same column, seeds and starts: ``method: pair`` through the node's
job (``sem_experiments.focus_sim.run_law``). Frames (every frame scanned, the start frame
included for the pair law), the final lens' distance from best focus (the simulator's truth,
in DOF), and the CPU time of the estimates. ``--approach`` gives MAPFoSt's result the final
approach from below that every job of ours makes (the simulated lens has 5 µm of play).

``--stigmation``: MAPFoSt's focus *and* astigmatism correction, as SBEMimage runs it (each
iteration jumps the WD by the defocus and moves the stigmators by the astigmatism estimate,
at most 8 iterations, stopping when the defocus is below DOF/8 and the astigmatism below
0.1 DOF), against our ``StigmationJob`` (``sem_experiments.focus_sim.run_stigmation``), from
best focus with an astigmatism that halves the sharpness, in six directions. The peer's
astigmatism comes in its own axes and units; SBEMimage calibrates a rotation and a scale
between them and the stigmators, and so does this benchmark, with a general 2 × 2 map: the
peer's readings of each stigmator set to ±1.5 DOF alone, on seed 99 at best focus. The
residual astigmatism is the simulator's truth after the last correction.
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault('OMP_NUM_THREADS', '1')

import numpy as np

from sem_core.optics import depth_of_field_of_pixel, semi_angle
from sem_experiments.focus_sim import column, halving_astigmatism, run_law, run_stigmation

SIZE, DWELL, CROP = 512, 180e-9, 256


def mapfost():
    try:
        from mapfost import mapfost as mf
    except ImportError as exc:
        raise SystemExit(f'mapfost is not installed ({exc}): .venv/bin/pip install -r '
                         'requirements-bench.txt') from None
    return mf


def estimate(mf, sem, c: float, d: float, na: float, px: float):
    """MAPFoSt's defocus [m] at c from frames at c − d and c + d; with its CPU seconds."""
    x, cpu = aberrations(mf, sem, c, d, na, px)
    return (None if x is None else float(x[0])), cpu


def aberrations(mf, sem, c: float, d: float, na: float, px: float):
    """MAPFoSt's [defocus, astigmatism x, astigmatism y] [m, in its own axes] at c from
    frames at c − d and c + d; with its CPU seconds."""
    ims = []
    for wd in (c - d, c + d):
        sem.set_working_distance(wd)
        ims.append(sem.acquire(SIZE, SIZE, DWELL).image.astype(np.float64))
    ref = [(SIZE - CROP) // 2] * 2
    t0 = time.process_time()
    _valid, _, res = mf.est_aberr(ims, [-d * 1e6, d * 1e6], pix_size_um=px * 1e6, num_aperture=na,
                              crop_ref=ref, crop_size=(CROP, CROP), test_ims_aligned=1)
    cpu = time.process_time() - t0
    if res is None:
        return None, cpu
    return np.asarray(res.x[:3], dtype=float) * 1e-6, cpu


def calibrate_na(mf, scene: str, mag: float) -> tuple[float, float]:
    """The NA that reads an induced defocus of 2 DOF as 2 DOF (seed 99); with θ."""
    sem = column(scene, mag, seed=99, stage_drift=0.0, drift_rate=0.0)
    first = sem.acquire(SIZE, SIZE, DWELL)
    best, st = first.truth['best_focus_wd'], first.state
    dof = depth_of_field_of_pixel(st.pixel_size, best, st.aperture)
    theta = semi_angle(st.aperture, best)
    lo, hi = math.log(theta / 64), math.log(theta)
    for _ in range(18):
        mid = 0.5 * (lo + hi)
        got, _ = estimate(mf, sem, best + 2 * dof, 1.5 * dof, math.exp(mid), st.pixel_size)
        if got is None or got < 2 * dof:       # too small an answer: a smaller NA
            hi = mid
        else:
            lo = mid
    return math.exp(0.5 * (lo + hi)), theta


def mapfost_run(mf, scene: str, mag: float, seed: int, offset: float, na: float,
                approach: bool = False):
    sem = column(scene, mag, seed=seed)
    first = sem.acquire(SIZE, SIZE, DWELL)
    best, st = first.truth['best_focus_wd'], first.state
    dof = depth_of_field_of_pixel(st.pixel_size, best, st.aperture)
    c, frames, cpu = best + offset * dof, 0, 0.0
    for _ in range(8):
        x, t = estimate(mf, sem, c, 1.5 * dof, na, st.pixel_size)
        frames, cpu = frames + 2, cpu + t
        if x is None:
            break
        c = c - x
        if abs(x) < dof / 8:
            break
    if approach:                          # ours added: the result approached from below
        sem.set_working_distance(c - 20e-6)
        sem.acquire(SIZE, SIZE, DWELL)
        frames += 2                          # that frame and the check at the result
    sem.set_working_distance(c)
    return frames, (sem.lens_working_distance() - best) / dof, cpu


def calibrate_stigmation(mf, scene: str, mag: float, na: float) -> np.ndarray:
    """M: the peer's astigmatism reading = M @ (stigmators) + its reading at 0 (seed 99, at
    best focus, each stigmator at ±1.5 DOF alone, pairs at ±1.5 DOF)."""
    sem = column(scene, mag, seed=99, stage_drift=0.0, drift_rate=0.0)
    first = sem.acquire(SIZE, SIZE, DWELL)
    best, st = first.truth['best_focus_wd'], first.state
    dof = depth_of_field_of_pixel(st.pixel_size, best, st.aperture)
    cols = []
    for axis in range(2):
        reads = []
        for sign in (1.0, -1.0):
            stig = np.zeros(2)
            stig[axis] = sign * 1.5 * dof
            sem.set_stigmator(*stig)
            x, _ = aberrations(mf, sem, best, 1.5 * dof, na, st.pixel_size)
            if x is None:
                raise SystemExit(f'MAPFoSt gave no estimate for the stigmation calibration '
                                 f'({scene} ×{mag:g}, axis {axis})')
            reads.append(x[1:3])
        cols.append((reads[0] - reads[1]) / (3.0 * dof))
    return np.stack(cols, axis=1)


def mapfost_stigmation_run(mf, scene: str, mag: float, seed: int, astig: np.ndarray,
                           na: float, M: np.ndarray):
    """SBEMimage's loop from best focus with the column's stigmators at ``astig`` [DOF]:
    (frames, residual / start by truth, |lens − best| in DOF, CPU per estimate)."""
    sem = column(scene, mag, seed=seed)
    first = sem.acquire(SIZE, SIZE, DWELL)
    best, st = first.truth['best_focus_wd'], first.state
    dof = depth_of_field_of_pixel(st.pixel_size, best, st.aperture)
    stig = astig * dof
    sem.set_stigmator(*stig)
    a0 = float(np.hypot(*(first.truth['astigmatism_x'] + stig[0],
                          first.truth['astigmatism_y'] + stig[1])))
    c, frames, cpu, lim = best, 0, 0.0, sem.s.stigmator_limit
    Minv = np.linalg.inv(M)
    for _ in range(8):
        x, t = aberrations(mf, sem, c, 1.5 * dof, na, st.pixel_size)
        frames, cpu = frames + 2, cpu + t
        if x is None:
            break
        c = c - x[0]
        step = Minv @ x[1:3]
        stig = np.clip(stig - step, -lim, lim)
        sem.set_stigmator(*stig)
        if abs(x[0]) < dof / 8 and float(np.hypot(*step)) < 0.1 * dof:
            break
    sem.set_working_distance(c)
    truth = sem.acquire(SIZE, SIZE, DWELL).truth     # not counted: only to read the truth
    left = float(np.hypot(truth['astigmatism_x'], truth['astigmatism_y']))
    return frames, left / a0, abs(sem.lens_working_distance() - best) / dof, \
        cpu / max(frames // 2, 1)


def stigmation_table(mf, seeds) -> None:
    print('| sample, magnification | astigmatism [DOF] | MAPFoSt frames median / max | '
          'MAPFoSt residual / start median / max | MAPFoSt |lens − best| median / max DOF | '
          'MAPFoSt CPU per estimate | ours frames | ours residual median / max | ours '
          '|lens − best| median / max DOF | ours CPU per job |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    angles = (0, 60, 120, 180, 240, 300)
    for scene, mag in (('particles', 12000.0), ('particles', 25000.0)):
        na, theta = calibrate_na(mf, scene, mag)
        M = calibrate_stigmation(mf, scene, mag, na)
        half = halving_astigmatism(scene, mag, SIZE, DWELL)
        peer, ours = [], []
        for seed in seeds:
            for ang in angles:
                a = half * np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang))])
                peer.append(mapfost_stigmation_run(mf, scene, mag, seed, a, na, M))
                sem = column(scene, mag, seed=seed)
                first = sem.acquire(SIZE, SIZE, DWELL)
                best = first.truth['best_focus_wd']
                dof = depth_of_field_of_pixel(first.state.pixel_size, best, sem.s.aperture)
                sem.set_stigmator(*(a * dof))
                t0 = time.process_time()
                r = run_stigmation(sem, best)
                ours.append((r.frames, r.residual_fraction if r.status == 'converged'
                             else math.nan, abs(r.error) / dof, time.process_time() - t0))
        p, o = np.array(peer), np.array(ours)
        print(f'| {scene}, ×{mag:g} (NA θ/{theta / na:.1f}; M {np.round(M, 2).tolist()}) | '
              f'{half:.2f} | {np.median(p[:, 0]):.0f} / {p[:, 0].max():.0f} | '
              f'{np.median(p[:, 1]):.3f} / {p[:, 1].max():.3f} | {np.median(p[:, 2]):.3f} / '
              f'{p[:, 2].max():.3f} | {np.median(p[:, 3]) * 1e3:.0f} ms | '
              f'{np.median(o[:, 0]):.0f} / {o[:, 0].max():.0f} | {np.nanmedian(o[:, 1]):.3f} / '
              f'{np.nanmax(o[:, 1]):.3f} | {np.median(o[:, 2]):.3f} / {o[:, 2].max():.3f} | '
              f'{np.median(o[:, 3]) * 1e3:.0f} ms (with rendering) |', flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='two seeds')
    parser.add_argument('--approach', action='store_true', help='MAPFoSt\'s result approached '
                        'from below by 20 µm, as our job does (2 frames more; lens play)')
    parser.add_argument('--stigmation', action='store_true', help='focus and astigmatism: '
                        'MAPFoSt as SBEMimage runs it against our StigmationJob')
    args = parser.parse_args()
    mf = mapfost()
    seeds = range(2) if args.quick else range(5)
    if args.stigmation:
        stigmation_table(mf, range(1) if args.quick else range(2))
        return
    print('| sample, magnification | starts | MAPFoSt frames median / max | MAPFoSt |error| '
          'r.m.s. / max DOF | MAPFoSt CPU per estimate | pair frames | pair |error| DOF | '
          'pair CPU per run |')
    print('|---|---|---|---|---|---|---|---|')
    for scene, mag in (('particles', 25000.0), ('sphere', 4850.0)):
        na, theta = calibrate_na(mf, scene, mag)
        for label, starts in (('±0.5–2 DOF', (-2.0, -1.0, 0.5, 2.0)),
                              ('10–40 DOF', (-30.0, -10.0, 15.0, 40.0))):
            mfr, merr, mcpu, pfr, perr, pcpu = [], [], [], [], [], []
            for seed in seeds:
                for off in starts:
                    n, e, t = mapfost_run(mf, scene, mag, seed, off, na, args.approach)
                    mfr.append(n)
                    merr.append(e)
                    mcpu.append(t / max(n // 2, 1))
                    sem = column(scene, mag, seed=seed)
                    first = sem.acquire(SIZE, SIZE, DWELL)
                    dof = depth_of_field_of_pixel(first.state.pixel_size,
                                                  first.truth['best_focus_wd'], sem.s.aperture)
                    t0 = time.process_time()
                    r = run_law(sem, 'pair', first.truth['best_focus_wd'] + off * dof)
                    pcpu.append(time.process_time() - t0)
                    pfr.append(r.frames)
                    perr.append(r.error / r.dof if r.status == 'converged' else math.nan)
            me, pe = np.array(merr), np.array(perr)
            print(f'| {scene}, ×{mag:g} (NA {na:.4g} = θ/{theta / na:.1f}) | {label} | '
                  f'{np.median(mfr):.0f} / {max(mfr)} | '
                  f'{np.sqrt(np.nanmean(me ** 2)):.3f} / {np.nanmax(np.abs(me)):.3f} | '
                  f'{np.median(mcpu) * 1e3:.0f} ms | {np.median(pfr):.0f} / {max(pfr)} | '
                  f'{np.sqrt(np.nanmean(pe ** 2)):.3f} / {np.nanmax(np.abs(pe)):.3f}'
                  f'{f" ({int(np.isnan(pe).sum())} failed)" if np.isnan(pe).any() else ""} | '
                  f'{np.median(pcpu) * 1e3:.0f} ms (with rendering) |', flush=True)


if __name__ == '__main__':
    main()
