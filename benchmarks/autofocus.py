"""Benchmark: the autofocus paper's protocols on the simulated SEM, our figures beside its own.

    .venv/bin/python benchmarks/autofocus.py [--quick]

Runs the node's laws and job (autofocus_node.laws / job / depth) closed on the simulated
column directly (``sem_experiments.focus_sim``: the same simulator the node talks to, on a
virtual clock), with the simulator's truth as the reference, all in one run:

0. compute: each focus measure and the per-frame work of the node at 512²;
1. Table I: global autofocus (servo) frames and time for α = 100…400 at ×4000/8000/10000;
2. Tables II/III: servo, search and ours (model) against best focus, 4 runs at ×4000, ×9000,
   ×13000, at 180 ns, with higher brightness (C1) and at 720 ns (C2);
3. depth repeatability: 5 runs of the depth-control scenario (cantilever onto micro-part);
4. topography of the step sample at ×3800 and the inclined plane at four angles;
5. the tracking depth fit the calibration records (``--only depth_fit``): its scatter over
   independent tracking runs of the still sphere (×4000, 256², the calibration experiment's
   Adam settings), for fits through 10, 20 and 40 samples, with Adam alone and with the
   estimate pulled towards the fit (``track_fit_pull`` 0.2);
6. (with 5) that fit for the sphere held at one point in 12 orientations of the robot: the
   bias that changes with the orientation, for two ROI sizes;
7. (with 5) the smoothness of noise-free sharpness curves over ±3 DOF: the centred sphere in
   the experiment's 36-px ROI and the particle sample, the largest departure of a step from
   what the curve's slope gives;
8. (``--only other_sem``) every law on another column written apart from the simulator
   (``sem_experiments.other_sem``: its own sample, blur law, noise, lens play and WD rounding),
   20 seeds from ±5 DOF, the laws working on the WD the column reports; beside them the
   paper's servo (α never halved) and search (its best step), the baselines;
9. (``--only pair``) the pair law against model, search and servo on three samples, from near
   and far, frames and final error against the simulator's best focus;
10. (``--only stigmation``) auto-stigmation (``autofocus_node.stigmation``) from focus, on
   the particles at three magnifications with an astigmatism that halves the sharpness and
   one of a third of it, in six directions: frames, the truth's residual astigmatism over the
   start's, the lens' final distance from best focus, CPU time per job;
11. (``--only calibration``) the pair law where the main job spends frames: its global
   autofocus and a calibration record's depth, beside the laws they use now.
Frame times are the scan times of the frames the law used (57 ms each at 512², 180 ns).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

os.environ.setdefault('OMP_NUM_THREADS', '1')

import cv2
import numpy as np

from autofocus_node.depth_control import DepthControl, still_estimate
from autofocus_node.job import FocusJob
from autofocus_node.laws import LAWS, AdamLaw, FocusContext, ModelLaw, Sample, tracking_peak
from autofocus_node.sharpness import MEASURES, sharpness
from sem_core.image import array_to_fields, image_to_array
from sem_core.optics import depth_of_field_of_pixel, semi_angle
from sem_core.transforms import Pose
from sem_experiments.calibration import sphere_roi
from sem_experiments.focus_sim import (
    column,
    focus_curve,
    halving_astigmatism,
    run_law,
    run_stigmation,
    sweep,
    track_still,
)
from sem_experiments.other_sem import OtherColumn

SIZE, DWELL = 512, 180e-9
# the depth experiment's ROIs (src/sem_experiments/sem_experiments/depth.py)
PART_ROI, PART_ROI_WIDE, CANT_ROI = [40, 360, 420, 90], [16, 340, 480, 160], [40, 40, 250, 180]


def dof_at(mag: float, wd: float = 9.6e-3) -> float:
    return 4 * 0.29 / (mag * SIZE) * wd / 100e-6


def compute() -> None:
    sem = column('particles', 9000.0)
    img = sem.acquire(SIZE, SIZE, DWELL).image
    print('\n### 0. Compute (one core, 512²)\n')
    print('| measure | ms per frame |')
    print('|---|---|')
    for name in MEASURES:
        sharpness(img, name)
        t0 = time.perf_counter()
        for _ in range(200):
            sharpness(img, name)
        print(f'| {name} | {(time.perf_counter() - t0) / 200 * 1e3:.3f} |')
    fields = array_to_fields(img, 'mono8')
    ctx = FocusContext(dof_at(9000.0), 3e-3, 50e-3)
    law = ModelLaw(ctx)
    law.start(Sample(9.6e-3, 5.0))
    for k, x in enumerate([9.8e-3, 9.4e-3, 9.62e-3, 9.58e-3, 9.61e-3]):
        law.samples.append(Sample(x, 5.0 + k))
    t0 = time.perf_counter()
    n = 50
    for _ in range(n):
        s = sharpness(image_to_array(fields), 'normalized_variance')
        law.samples.pop()
        law.update(Sample(9.605e-3, s))
    per_frame = (time.perf_counter() - t0) / n
    adam = AdamLaw(ctx)
    adam.start(Sample(9.6e-3, 5.0))
    t0 = time.perf_counter()
    for k in range(n):
        adam.update(Sample(9.6e-3 + k * 1e-6, sharpness(image_to_array(fields))))
    per_adam = (time.perf_counter() - t0) / n
    print(f'\nPer-frame work of the node (image to array, sharpness, law step): model law '
          f'{per_frame * 1e3:.2f} ms (with its Lorentzian fit over 7 samples), Adam '
          f'{per_adam * 1e3:.2f} ms; target ≤ 2.4 ms.')


def particles(mag: float, seed: int, **kw):
    """The gold-on-silicon sample at a random height (best focus off the step grid)."""
    depth = 9.6e-3 + np.random.default_rng(seed).uniform(-40e-6, 40e-6)
    return column('particles', mag, seed=seed, scene_args={'depth': repr(depth)}, **kw)


def table1(quick: bool) -> None:
    print('\n### 1. Global autofocus (servo) with α (paper Table I, seconds)\n')
    print('Start 0.5 mm above focus, the particle sample. Cells: frames, scan time (57 ms a '
          'frame at 512², 180 ns), final error against best focus. The paper\'s times are '
          'of iterations of about 0.3 s (its Fig. 6), so its frames are its seconds / 0.3. '
          'Rise: normalized variance at focus over that at the start.\n')
    paper = {4000: (11.7, 7.7, 5.1, 4.1), 8000: (12.9, 6.5, 4.8, 3.7),
             10000: (10.6, 7.9, 4.3, 4.1)}
    alphas = (10, 20, 30, 40, 100, 200, 300, 400)
    print('| mag | rise | ' + ' | '.join(f'α={a}' for a in alphas)
          + ' | paper s (α=100…400) | paper frames |')
    print('|---|---|' + '---|' * (len(alphas) + 2))
    for mag in (4000, 8000, 10000):
        cells = []
        rise = []
        for a in alphas:
            sem = particles(float(mag), seed=a)
            best = sem.acquire(SIZE, SIZE, DWELL).truth['best_focus_wd']
            run = run_law(sem, 'servo', best - 0.5e-3, alpha=float(a))
            if run.samples:
                rise.append(max(x.s for x in run.samples) / run.samples[0].s)
            cells.append(f'{run.frames} fr, {run.seconds:.2f} s, {run.error * 1e6:+.1f} µm'
                         if run.status == 'converged' else f'failed ({run.frames} fr)')
        print(f'| ×{mag} | {np.median(rise):.1f}× | ' + ' | '.join(cells) + ' | '
              + ', '.join(f'{t:g}' for t in paper[mag]) + ' | '
              + ', '.join(f'{t / 0.3:.0f}' for t in paper[mag]) + ' |', flush=True)
        if quick:
            break


PAPER_T2 = {  # mag: (ours S, ours R, search S, search R) in mm
    4000: (0.003, 0.056, 0.010, 0.067), 9000: (0.005, 0.045, 0.008, 0.053),
    13000: (0.004, 0.026, 0.029, 0.082)}
PAPER_T3 = {'C1': {4000: (0.0045, 0.0517, 0.0081, 0.0704), 9000: (0.0049, 0.0431, 0.0073, 0.0513),
                   13000: (0.0037, 0.029, 0.0089, 0.054)},
            'C2': {4000: (0.0027, 0.0401, 0.0064, 0.066), 9000: (0.0024, 0.0339, 0.0041, 0.0716),
                   13000: (0.0033, 0.0114, 0.0052, 0.042)}}


def tables23(quick: bool) -> dict:
    print('\n### 2. Accuracy against best focus (paper Tables II and III)\n')
    print('S = standard deviation, R = RMSE of the lens focal plane against best focus, '
          'µm; frames and scan seconds per run (mean of 4 runs from ±0.3 and ±0.5 mm); '
          'search as the papers ran it, its best step (the node\'s refines it).\n')
    print('| case | mag | DOF µm | servo S / R | frames, s | search S / R | frames, s | '
          'ours S / R | frames, s | paper servo S / R | paper search S / R |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    cases = {'base': {}, 'C1': {'brightness': 0.3}, 'C2': {}}
    summary = {}
    for case, settings in cases.items():
        dwell = 720e-9 if case == 'C2' else DWELL
        for mag in (4000, 9000, 13000):
            row = {}
            for law in ('servo', 'search', 'model'):
                errs, frames, secs = [], [], []
                for k, off in enumerate((-0.5e-3, -0.3e-3, 0.3e-3, 0.5e-3)):
                    sem = particles(float(mag), seed=10 * k + 1, **settings)
                    best = sem.acquire(SIZE, SIZE, dwell).truth['best_focus_wd']
                    # the search as the papers ran it (the best step), their baseline
                    extra = {'refine': False} if law == 'search' else {}
                    run = run_law(sem, law, best + off, dwell=dwell, **extra)
                    errs.append(run.error if run.status == 'converged' else math.nan)
                    frames.append(run.frames)
                    secs.append(run.seconds)
                e = np.array(errs)
                row[law] = (float(np.nanstd(e)), float(np.sqrt(np.nanmean(e ** 2))),
                            float(np.mean(frames)), float(np.mean(secs)),
                            int(np.sum(~np.isfinite(e))))
            summary[(case, mag)] = row
            paper = PAPER_T2[mag] if case == 'base' else PAPER_T3[case][mag]

            def cell(r):
                fail = f' ({r[4]} failed)' if r[4] else ''
                return f'{r[0] * 1e6:.1f} / {r[1] * 1e6:.1f}{fail} | {r[2]:.1f}, {r[3]:.2f}'
            print(f'| {case} | ×{mag} | {dof_at(mag) * 1e6:.1f} | {cell(row["servo"])} | '
                  f'{cell(row["search"])} | {cell(row["model"])} | '
                  f'{paper[0] * 1e3:.1f} / {paper[1] * 1e3:.1f} | '
                  f'{paper[2] * 1e3:.1f} / {paper[3] * 1e3:.1f} |')
            if quick:
                return summary
    return summary


def verdict(summary: dict) -> None:
    print('\nTargets (same runs):')
    for (case, mag), row in summary.items():
        sv, se, mo = row['servo'], row['search'], row['model']
        print(f'- {case} ×{mag}: servo {se[2] / sv[2]:.1f}× fewer frames than search '
              f'(target ≥ 2.5); ours {se[2] / mo[2]:.1f}× fewer (target ≥ 5), RMSE ratio '
              f'{mo[1] / se[1]:.2f} (target ≤ 0.5)')
    frames = [x for row in summary.values() for x in [row['model'][2]]]
    print(f'- ours: mean frames per run {np.mean(frames):.1f} over all cases (target median ≤ 8 '
          'from up to 40 DOF: see the 40-DOF runs below)')
    far = []
    for k, off in enumerate((-40, -20, 20, 40, -30, 30, -10, 10)):
        sem = particles(9000.0, seed=100 + k)
        best = sem.acquire(SIZE, SIZE, DWELL).truth['best_focus_wd']
        far.append(run_law(sem, 'model', best + off * dof_at(9000.0)))
    fr = [r.frames for r in far]
    print(f'- ours from ±10…40 DOF at ×9000 (8 runs): median {np.median(fr):.1f} frames, '
          f'max {max(fr)}, RMSE {np.sqrt(np.mean([r.error ** 2 for r in far])) * 1e6:.2f} µm, '
          f'{sum(r.status != "converged" for r in far)} failed')


class Tracker:
    """Dithered Adam tracking in an ROI on the simulated column (what autofocus_node does
    while tracking); ``step()`` scans a frame and gives the depth fit [m] and its period [s]."""

    def __init__(self, sem, ctx: FocusContext, start_wd: float, roi):
        self.sem, self.ctx, self.roi, self.frames = sem, ctx, roi, 0
        self.law = AdamLaw(ctx, alpha=0.25 * ctx.dof, converge=False, dither=0.3 * ctx.dof)
        sem.set_working_distance(start_wd)
        img = sem.acquire(SIZE, SIZE, DWELL).image
        self.d = self.law.start(Sample(start_wd, sharpness(img, 'brenner', roi)))

    def step(self) -> tuple[float, float]:
        self.sem.set_working_distance(self.d.wd)
        acq = self.sem.acquire(SIZE, SIZE, DWELL)
        self.frames += 1
        self.d = self.law.update(Sample(self.d.wd, sharpness(acq.image, 'brenner', self.roi)))
        peak = tracking_peak(self.law.samples, 10, self.ctx.dof)
        return (self.law.estimate if peak is None else peak), acq.period

    def still(self, n: int = 8) -> float:
        return still_estimate([self.step()[0] for _ in range(2 * n)], n)


def depth_run(k: int):
    """One run of the depth control (what experiment.sh depth does over ROS, with its ROIs
    and passes): the model law in an ROI on the part and its edge, tracking still on its top
    face; the model law on the cantilever, then DepthControl (what the depth_control node
    runs) on its tracking depth, the robot moving between frames at the speed it gives."""
    sem = column('cantilever', 8300.0, seed=k, hysteresis=5e-6)
    home = sem.scene.default_tcp_pose
    part_top = sem.renderer.surface_depth(0.0, 10e-6, {'sem': Pose.identity(), 'tcp': home})
    # The cantilever's top face (1 µm above its TCP) starts 60…160 µm above the part.
    z = [part_top - (60e-6 + 25e-6 * k) + 1e-6]
    sem.tcp_pose = lambda t: Pose(home.R, np.array([*home.p[:2], z[0]]))
    dof = dof_at(8300.0)
    ctx = FocusContext(dof, 3e-3, 50e-3)
    first = sem.acquire(SIZE, SIZE, DWELL)
    part = run_law(sem, 'model', first.truth['lens_wd'], roi=PART_ROI_WIDE)
    if part.status != 'converged':
        return f'- run {k + 1}: autofocus on the part {part.status}'
    tracked = Tracker(sem, ctx, part.result, PART_ROI)
    part_depth = tracked.still()
    cant = run_law(sem, 'model', part_depth, roi=CANT_ROI)
    if cant.status != 'converged':
        return f'- run {k + 1}: autofocus on the cantilever {cant.status}'
    tracker = Tracker(sem, ctx, cant.result, CANT_ROI)

    control = DepthControl(part_depth, dof)
    t = 0.0
    while not control.done and tracker.frames < 4000:
        est, period = tracker.step()
        t += period
        control.depth(est, t)
        z[0] += control.speed(t) * period                  # the robot moves
    if control.phase != 'done':
        return f'- run {k + 1}: depth control {control.phase}: {control.failure}'
    passes = control.passes
    frames = part.frames + tracked.frames + cant.frames + tracker.frames
    tcp = {'sem': Pose.identity(), 'tcp': sem.tcp_pose(0.0)}
    final_top = sem.renderer.surface_depth(home.p[0] - 2e-6, home.p[1], tcp)
    return part_top, part_depth, final_top, len(passes), frames


def depth_control(quick: bool) -> None:
    """The cantilever (robot) is brought down onto the micro-part's depth of field."""
    print('\n### 3. Depth control: cantilever onto the micro-part, ×8300 (paper: std 1.18 µm)\n')
    finals, frames = [], []
    runs = 2 if quick else 5
    for k in range(runs):
        r = depth_run(k)
        if isinstance(r, str):
            print(r)
            continue
        part_top, part_depth, final_top, n_passes, n_frames = r
        finals.append(final_top)
        frames.append(n_frames)
        print(f'- run {k + 1}: part at {part_depth * 1e3:.4f} mm (true {part_top * 1e3:.4f}); '
              f'stopped with the cantilever top at {final_top * 1e3:.4f} mm, '
              f'{(part_top - final_top) * 1e6:.1f} µm above the part; {n_passes} passes, '
              f'{n_frames} frames')
    print(f'\nStandard deviation of the final depth: {np.std(finals) * 1e6:.2f} µm over '
          f'{len(finals)} of {runs} runs (paper 1.18 µm; target ≤ 0.5 µm); '
          f'{np.mean(frames):.0f} frames per run.')


def topography(quick: bool) -> None:
    print('\n### 4. Topography (paper Table IV) and orientation (Tables V, VI)\n')
    sem = column('steps', 3800.0, hysteresis=5e-6)
    dof = dof_at(3800.0)
    topo, px = sweep(sem, 9.05e-3, 9.65e-3, dof / 6, window=(32, 32))
    result = topo.result(dof, px)
    heights = result.step_heights()
    true = [454.7e-6, 503.5e-6, 515.3e-6]
    print(f'Step sample, ×3800, DOF {dof * 1e6:.1f} µm, {len(topo.wds)} frames, 32×32-px '
          f'windows: {len(result.levels)} levels.\n')
    print('| step | true µm | ours µm | error µm | paper obtained µm | paper error µm |')
    print('|---|---|---|---|---|---|')
    paper = {454.7: (445.5, 9.2), 503.5: (507.8, 4.3), 515.3: (526.9, 11.6)}
    for t in true:
        got = min(heights, key=lambda h: abs(h - t)) if heights else math.nan
        p = paper[round(t * 1e6, 1)]
        print(f'| {t * 1e6:.1f} | {t * 1e6:.1f} | {got * 1e6:.1f} | {(got - t) * 1e6:+.1f} | '
              f'{p[0]} | {p[1]} |')
    print('\n| angle ° | ours ° | error ° | plane r.m.s. µm |')
    print('|---|---|---|---|')
    errs = []
    for degrees in ((27.13,) if quick else (27.13, 45.19, 58.70, 69.31)):
        a = math.radians(degrees)
        sem = column('inclined', 5300.0, hysteresis=5e-6, scene_args={'inclination': repr(a)})
        px = 0.29 / (5300 * SIZE)
        d5 = dof_at(5300.0)
        span = 256 * px * math.tan(a) + 2 * d5
        topo, px = sweep(sem, 9.6e-3 - span, 9.6e-3 + span, d5 / 6)
        plane = topo.result(d5, px).plane
        got = math.degrees(plane.inclination)
        errs.append(got - degrees)
        print(f'| {degrees} | {got:.3f} | {got - degrees:+.3f} | {plane.rmse * 1e6:.2f} |')
    print(f'\nAngle RMSE {np.sqrt(np.mean(np.square(errs))):.3f}° (paper 0.083°, target ≤ 0.05°).')


def depth_fit(quick: bool) -> None:
    """What one calibration record's depth is worth: tracking_peak at the end of separate
    tracking runs of the still sphere (each its own noise seed, started within ±0.2 DOF of
    the focus), against the simulator's best focus, with Adam alone and with the estimate
    pulled towards the fit after each step (``AdamLaw.recentre``, the node's
    ``track_fit_pull``). Consecutive fits of one run share most of their samples and scatter
    far less than fits of separate windows."""
    print('\n### 5. Tracking depth fit, ×4000, 256², Adam α 0.1 DOF, dither ±0.5 DOF, Brenner '
          'in an 80-px ROI\n')
    runs, frames = (6, 60) if quick else (16, 60)
    rows = []
    for pull in (0.0, 0.2):
        rng = np.random.default_rng(0)
        errs = {10: [], 20: [], 40: []}
        for k in range(runs):
            law, best, dof = track_still(column('sphere', 4000.0, seed=100 + k), frames,
                                         rng.uniform(-0.2, 0.2), pull)
            for n in errs:
                peak = tracking_peak(law.samples, n, dof)
                errs[n].append(math.nan if peak is None else peak - best)
        rows += [(pull, n, np.array(e) * 1e6) for n, e in errs.items()]
    print(f'DOF {dof * 1e6:.1f} µm, {runs} runs of {frames} frames\n')
    print('| pull towards the fit | samples in the fit | mean − best focus [µm] | '
          'std over runs [µm] |')
    print('|---|---|---|---|')
    for pull, n, e in rows:
        print(f'| {pull:g} | {n} | {np.nanmean(e):+.2f} | {np.nanstd(e):.2f} |')
    base = {n: np.nanstd(e) for p_, n, e in rows if p_ == 0.0}
    ratios = ', '.join(f'{base[n] / np.nanstd(e):.1f}× through {n}' for p_, n, e in rows
                       if p_ > 0)
    print(f'\nscatter without the pull / with it: {ratios}')


def depth_fit_orientation(quick: bool) -> None:
    """The depth fit of the still sphere held at one point in the robot's orientations (the
    calibration's records; the true robot model's inverse kinematics), pulled onto the fit:
    what changes with the orientation (texture and micro-beam in the ROI) is a bias the
    calibration sees as depth noise. Two noise seeds per orientation separate it from the
    scatter of the fit itself."""
    import yaml

    from calibration_node.point_link import PAPER_RANGES, random_orientations
    from sem_core.kinematics import KinematicModel
    root = Path(__file__).resolve().parents[1]
    true = KinematicModel.load(root / 'config' / 'robot_true.yaml')
    cam = yaml.safe_load((root / 'config' / 'sem_camera_node.yaml').read_text())
    base = cam['/**']['ros__parameters']['robot_base_pose']
    robot_base = Pose.from_xyz_rpy(base[:3], base[3:])
    p0 = true.tcp_position(np.zeros(6))
    n = 6 if quick else 12
    poses = [Pose.from_matrix(true.tcp_pose(true.inverse_position(p0, q)).homogeneous)
             for q in [np.zeros(6), *random_orientations(n - 1, 5, PAPER_RANGES)]]
    print(f'\n### 6. Depth fit over {n} orientations of the sphere (paper ranges), pulled '
          '(0.2), 20 samples, two seeds each\n')
    print('| ROI | std over orientations [µm] | seed-to-seed std [µm] |')
    print('|---|---|---|')
    for size in (80, 44):
        roi = (128 - size // 2, 128 - size // 2, size, size)
        e = np.zeros((n, 2))
        for i, pose in enumerate(poses):
            for j in range(2):
                sem = column('sphere', 4000.0, seed=200 + 7 * i + j, drift_rate=0.0,
                             stage_drift=0.0, robot_base=robot_base)
                sem.tcp_pose = lambda t, pose=pose: pose
                law, best, dof = track_still(sem, 60, pull=0.2, roi=roi)
                e[i, j] = (tracking_peak(law.samples, 20, dof) - best) * 1e6
        seeds = math.sqrt(float(np.mean(np.var(e, axis=1, ddof=1))))
        print(f'| {size} px | {np.std(e.mean(axis=1)):.2f} | {seeds:.2f} |')


def focus_curve_steps(quick: bool) -> None:
    """Noise-free sharpness curves over ±3 DOF (``focus_sim.focus_curve``): the still sphere
    in the calibration experiment's 36-px ROI (×4000, 256², 7.5 µs) and the particle sample
    (×25000, 512², 180 ns). A real column's curve is smooth: each step between neighbouring
    working distances should be what the curve's own slope gives (the mean of the two
    neighbouring steps); the table gives the largest departure from that."""
    n = 121 if quick else 601
    print(f'\n### 7. Smoothness of noise-free sharpness curves, ±3 DOF in {n - 1} steps\n')
    print('| sample | measure | WD step [µm] | peak [DOF] | max/min | largest departure | '
          'at [DOF] | step | slope gives |')
    print('|---|---|---|---|---|---|---|---|---|')
    cases = [('sphere, 36-px ROI', 'sphere', 4000.0, 256, 7.5e-6, sphere_roi(256, 256)),
             ('particles, frame', 'particles', 25000.0, 512, 180e-9, None)]
    for label, scene, mag, size, dwell, roi in cases:
        for measure in ('normalized_variance', 'brenner'):
            c = focus_curve(scene, mag, size, dwell, roi, 3.0, n, measure)
            i, excess, step, slope = c.largest_step()
            print(f'| {label} | {measure} | {(c.offsets[1] - c.offsets[0]) * 1e6:.2f} | '
                  f'{c.offsets[np.argmax(c.values)] / c.dof:+.3f} | '
                  f'{c.values.max() / c.values.min():.2f} | {excess * 100:.2f} % | '
                  f'{c.offsets[i] / c.dof:+.2f} | {step * 100:+.2f} % | {slope * 100:+.2f} % |',
                  flush=True)


def other_column_run(law: str, offset_dof: float, seed: int, **law_args):
    """One run of ``law`` on OtherColumn from ``offset_dof`` DOF off its best focus:
    (status, frames, lens − best focus [m], DOF [m])."""
    col = OtherColumn(seed=seed)
    dof = depth_of_field_of_pixel(col.pixel_size, col.best_focus, col.aperture)
    col.set_wd(col.best_focus + offset_dof * dof)
    col.focus = col.wd                       # the lens starts settled, no play pending
    ctx = FocusContext(dof, 3e-3, 50e-3, pixel_size=col.pixel_size,
                       semi_angle=semi_angle(col.aperture, col.wd))
    rule = LAWS[law](ctx, **law_args)
    job = FocusJob(rule, ctx, col.wd, 0.0, 1e9)

    def sample() -> Sample:
        img = col.render()
        return Sample(col.wd, sharpness(img, 'normalized_variance'), None,
                      img if rule.uses_images else None)

    cmd = job.begin(sample())
    while cmd is not None and job.frames < 2000:
        for wd in (*cmd.via, cmd.wd):        # in order; the law gets the WD the column
            col.set_wd(wd)                   # reports
        cmd = job.on_sample(sample(), 0.0)
    return job.status, job.frames, col.focus - col.best_focus, dof


def other_sem(quick: bool) -> None:
    seeds = range(30, 34) if quick else range(30, 50)
    print('\n### 8. The laws on another column (src/sem_experiments/sem_experiments/other_sem.py), '
          f'{len(seeds)} seeds from ±5 DOF\n')
    dof = None
    rows = {}
    for label, law, kw in (('model (default)', 'model', {}), ('pair', 'pair', {}),
                           ('servo', 'servo', {}),
                           ('servo, paper (α never halved)', 'servo',
                            {'reversal_gain': 1.0}),
                           ('search', 'search', {}),
                           ('search, paper (best step)', 'search', {'refine': False}),
                           ('adam', 'adam', {})):
        errs, frames, failed = [], [], 0
        for seed in seeds:
            status, n, err, dof = other_column_run(law, 5.0 if seed % 2 else -5.0, seed, **kw)
            frames.append(n)
            if status == 'converged':
                errs.append(err)
            else:
                failed += 1
        e = np.array(errs) if errs else np.array([math.nan])
        rows[label] = (failed, float(np.sqrt(np.mean(e ** 2))), float(np.max(np.abs(e))),
                       float(np.median(frames)), int(max(frames)))
    print(f'DOF {dof * 1e6:.1f} µm (DOF/4 {dof / 4 * 1e6:.1f} µm); errors of the converged '
          'runs, the lens against best focus\n')
    print('| law | failed | RMSE µm | max µm | frames median | max | frames / paper search |')
    print('|---|---|---|---|---|---|---|')
    base = rows['search, paper (best step)'][3]
    for label, (failed, rmse, worst, med, most) in rows.items():
        print(f'| {label} | {failed} | {rmse * 1e6:.1f} | {worst * 1e6:.1f} | {med:.0f} | '
              f'{most} | {med / base:.2f} |')


def pair_frames(quick: bool) -> None:
    """9. The pair law (issue 24) against the other laws, on the simulated column (lens play
    included), judged by its truth: frames (the start frame and every probe counted) and the
    lens' final distance from best focus, from near (±0.5-2 DOF) and far (10-40 DOF)."""
    seeds = range(2) if quick else range(5)
    cases = (('particles', 25000.0), ('sphere', 4850.0), ('steps', 3800.0))
    near, far = (-2.0, -1.0, 0.5, 2.0), (-30.0, -10.0, 15.0, 40.0)
    laws = ('pair', 'model', 'search', 'servo')
    print(f'\n### 9. The pair law against the others ({len(seeds)} seeds × 4 starts per '
          'cell; frames median / max; |lens − best focus| r.m.s. / max in DOF)\n')
    print('| sample, magnification | starts | ' + ' | '.join(laws) + ' |')
    print('|---|---|' + '---|' * len(laws))
    rmse = {law: [] for law in laws}
    for scene, mag in cases:
        for label, starts in (('±0.5–2 DOF', near), ('10–40 DOF', far)):
            cells = []
            for law in laws:
                frames, errs, failed = [], [], 0
                for seed in seeds:
                    for off in starts:
                        sem = column(scene, mag, seed=seed)
                        first = sem.acquire(SIZE, SIZE, DWELL)
                        best = first.truth['best_focus_wd']
                        dof = depth_of_field_of_pixel(first.state.pixel_size, best,
                                                      sem.s.aperture)
                        r = run_law(sem, law, best + off * dof)
                        frames.append(r.frames)
                        if r.status == 'converged':
                            errs.append(r.error / r.dof)
                        else:
                            failed += 1
                e = np.array(errs) if errs else np.array([math.nan])
                if label.startswith('±'):
                    rmse[law].extend(errs)
                cells.append(f'{np.median(frames):.0f} / {max(frames)}; '
                             f'{np.sqrt(np.mean(e ** 2)):.3f} / {np.max(np.abs(e)):.3f}'
                             + (f' ({failed} failed)' if failed else ''))
            print(f'| {scene}, ×{mag:g} | {label} | ' + ' | '.join(cells) + ' |', flush=True)
    base = float(np.sqrt(np.mean(np.array(rmse['search']) ** 2)))
    print('\nfrom ±0.5–2 DOF, r.m.s. error against the search\'s in the same runs: ' +
          ', '.join(f'{law} {np.sqrt(np.mean(np.array(v) ** 2)) / base:.2f}×'
                    for law, v in rmse.items()))


def stigmation(quick: bool) -> None:
    """10. Auto-stigmation (issue 24, item 2) from best focus on the simulated column (lens
    play, drift and noise as shipped), judged by its truth."""
    seeds = range(1) if quick else range(2)
    angles = (0, 60, 120, 180, 240, 300)
    print('\n### 10. Auto-stigmation from best focus (particles; 6 directions × '
          f'{len(seeds)} seeds per row; frames counted with the start frame)\n')
    print('| magnification | astigmatism [DOF] | sharpness at the start / stigmated | converged '
          '| frames median / max | residual / start (truth) median / max | |lens − best| '
          'median / max [DOF] | CPU per job |')
    print('|---|---|---|---|---|---|---|---|')
    for mag in ((25000.0,) if quick else (6000.0, 12000.0, 25000.0)):
        half = halving_astigmatism('particles', mag, SIZE, DWELL)
        for a_dof in (half, half / 3):
            if not math.isfinite(a_dof):
                print(f'| ×{mag:g} | no astigmatism within the stigmator limit halves the '
                      'sharpness | | | | | | |')
                continue
            frames, resid, errs, cpu, ratios, ok = [], [], [], [], [], 0
            for seed in seeds:
                for ang in angles:
                    sem = column('particles', mag, seed=seed)
                    first = sem.acquire(SIZE, SIZE, DWELL)
                    best = first.truth['best_focus_wd']
                    dof = depth_of_field_of_pixel(first.state.pixel_size, best,
                                                  sem.s.aperture)
                    a = a_dof * dof * np.array([math.cos(math.radians(ang)),
                                                math.sin(math.radians(ang))])
                    sem.set_stigmator(*a)
                    c0 = time.process_time()
                    r = run_stigmation(sem, best)
                    cpu.append(time.process_time() - c0)
                    ok += r.status == 'converged'
                    frames.append(r.frames)
                    resid.append(r.residual_fraction)
                    errs.append(abs(r.error) / dof)
                    ratios.append(r.sharpness_end / r.sharpness_start)
            print(f'| ×{mag:g} | {a_dof:.2f} | 1 / {np.median(ratios):.2f} | {ok}/{len(frames)} '
                  f'| {np.median(frames):.0f} / {max(frames)} | {np.median(resid):.3f} / '
                  f'{max(resid):.3f} | {np.median(errs):.3f} / {max(errs):.3f} | '
                  f'{np.median(cpu) * 1e3:.0f} ms |', flush=True)


def where_frames_are_precious(quick: bool) -> None:
    """11. (``--only calibration``) issue 24's item 5: the pair law where the main job spends
    frames, on its own column (the sphere at ×4000, 256², 7.5 µs). (a) Its global autofocus
    (whole frame, normalized variance) from the camera's shipped WD and 20 µm either side,
    pair against model, the law it ships with. (b) A calibration record's depth: the pair law
    run on the still sphere in the record's ROI (36 px at the centre) from within ±0.2 DOF,
    against the tracking depth fit the records take (20 samples, pull 0.2, 30 frames), both
    judged by the lens' final distance from best focus (the fit: its peak's)."""
    seeds = range(3) if quick else range(8)
    size, dwell = 256, 7.5e-6
    roi = sphere_roi(size, size)
    print('\n### 11. The pair law where the main job spends frames (sphere ×4000, 256², '
          f'7.5 µs; {len(seeds)} seeds per row)\n')
    print('| job | law | frames median / max | lens − best focus: mean / std / max |·| [µm] '
          '| failed |')
    print('|---|---|---|---|---|')
    for law in ('pair', 'model'):
        frames, errs, failed = [], [], 0
        for seed in seeds:
            for start in (9.58e-3, 9.6e-3, 9.62e-3):
                r = run_law(column('sphere', 4000.0, seed=seed), law, start, size=size,
                            dwell=dwell)
                frames.append(r.frames)
                if r.status == 'converged':
                    errs.append(r.error)
                else:
                    failed += 1
        e = np.array(errs or [math.nan]) * 1e6
        print(f'| global autofocus, from 9.58/9.60/9.62 mm | {law} | {np.median(frames):.0f} / '
              f'{max(frames)} | {np.mean(e):+.2f} / {np.std(e):.2f} / {np.max(np.abs(e)):.2f} '
              f'| {failed} |', flush=True)
    rng = np.random.default_rng(0)
    frames = {'pair': [], 'tracking fit': []}
    errs = {'pair': [], 'tracking fit': []}
    for seed in seeds:
        off = rng.uniform(-0.2, 0.2)
        sem = column('sphere', 4000.0, seed=200 + seed)
        first = sem.acquire(size, size, dwell)
        best = first.truth['best_focus_wd']
        dof = 4 * first.state.pixel_size * best / sem.s.aperture
        r = run_law(sem, 'pair', best + off * dof, roi=roi, size=size, dwell=dwell,
                    measure='brenner')
        frames['pair'].append(r.frames)
        errs['pair'].append(r.error if r.status == 'converged' else math.nan)
        law, best, dof = track_still(column('sphere', 4000.0, seed=200 + seed), 29, off, 0.2,
                                     roi=tuple(roi))
        peak = tracking_peak(law.samples, 20, dof)
        frames['tracking fit'].append(30)
        errs['tracking fit'].append(math.nan if peak is None else peak - best)
    for name in frames:
        e = np.array(errs[name]) * 1e6
        print(f'| a calibration record, from ±0.2 DOF | {name} | {np.median(frames[name]):.0f} '
              f'/ {max(frames[name])} | {np.nanmean(e):+.2f} / {np.nanstd(e):.2f} / '
              f'{np.nanmax(np.abs(e)):.2f} | {int(np.isnan(e).sum())} |', flush=True)

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='one row of each table')
    parser.add_argument('--only', choices=['depth_fit', 'accuracy', 'other_sem', 'depth_control',
                                               'focus_curve', 'pair', 'stigmation',
                                               'calibration'],
                        help='run only this part')
    args = parser.parse_args()
    cv2.setNumThreads(1)
    t0 = time.time()
    if args.only in ('accuracy', 'other_sem', 'depth_control', 'focus_curve', 'pair',
                     'stigmation', 'calibration'):
        if args.only == 'pair':
            pair_frames(args.quick)
        elif args.only == 'calibration':
            where_frames_are_precious(args.quick)
        elif args.only == 'stigmation':
            stigmation(args.quick)
        elif args.only == 'accuracy':
            verdict(tables23(args.quick))
        elif args.only == 'depth_control':
            depth_control(args.quick)
        elif args.only == 'focus_curve':
            focus_curve_steps(args.quick)
        else:
            other_sem(args.quick)
        print(f'\n(benchmark took {time.time() - t0:.0f} s)')
        return
    if args.only is None:
        compute()
        table1(args.quick)
        verdict(tables23(args.quick))
        depth_control(args.quick)
        topography(args.quick)
    depth_fit(args.quick)
    depth_fit_orientation(args.quick)
    focus_curve_steps(args.quick)
    if args.only is None:
        other_sem(args.quick)
        pair_frames(args.quick)
        stigmation(args.quick)
        where_frames_are_precious(args.quick)
    print(f'\n(benchmark took {time.time() - t0:.0f} s)')


if __name__ == '__main__':
    main()
