"""Point-link solver benchmark: accuracy and solve time on synthetic acquisitions.

  .venv/bin/python benchmarks/calibration.py

Data sets come from config/robot_true.yaml (calibration_node.point_link.synthetic_dataset:
random orientations over the paper's ranges Δθx 75°, Δθy 6°, Δθz 7.5°, centring error
0.1 µm r.m.s. in the image plane and 0.5 µm along the beam, base x); the nominal model is
config/robot_nominal.yaml. The open-loop error is the largest true TCP displacement over 40
new orientations when the stages follow the model's inverse kinematics (the paper's rotation
about the object). Baseline in the same process: the same fit with finite-difference
Jacobians; plain least squares against the estimated residual weighting (the default).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from calibration_node.acquisition import design_orientations
from calibration_node.point_link import (
    PAPER_RANGES,
    WEIGHTINGS,
    PointLinkSolver,
    open_loop_error,
    synthetic_dataset,
)
from sem_core.kinematics import KinematicModel

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    true = KinematicModel.load(ROOT / 'config' / 'robot_true.yaml')
    nominal = KinematicModel.load(ROOT / 'config' / 'robot_nominal.yaml')
    print(f'nominal model open-loop error: {open_loop_error(nominal, true) * 1e6:.1f} µm '
          '(paper: hundreds of µm)')
    print('\n| configurations | identifiable | solve s | held-out µm | spread µm | open-loop '
          'max µm | target |')
    print('|---|---|---|---|---|---|---|')
    for n, target in ((50, 0.5), (10000, 30.0)):
        q = synthetic_dataset(true, n, seed=n)
        t0 = time.perf_counter()
        res = PointLinkSolver(nominal).solve(q, folds=0)
        dt = time.perf_counter() - t0
        held = (f'{PointLinkSolver(nominal).solve(q, folds=5).holdout * 1e6:.3f}'
                if n <= 1000 else '— (not run)')
        print(f'| {n} | {int(res.identifiable.sum())}/{len(res.names)} | {dt:.3f} | '
              f'{held} | {res.spread * 1e6:.3f} | '
              f'{open_loop_error(res.model, true) * 1e6:.3f} | solve ≤ {target} s, open loop '
              f'≤ 1 µm |')
    q = synthetic_dataset(true, 50, seed=50)
    t0 = time.perf_counter()
    PointLinkSolver(nominal, exact_jacobian=False).solve(q, folds=0)
    fd = time.perf_counter() - t0
    t0 = time.perf_counter()
    PointLinkSolver(nominal).solve(q, folds=0)
    ex = time.perf_counter() - t0
    print(f'\n50 configurations: exact Jacobian {ex:.3f} s, finite differences {fd:.3f} s '
          f'(ratio {fd / ex:.1f}×)')
    weightings(nominal, true)
    designs(nominal, true)
    return 0


def weightings(nominal: KinematicModel, true: KinematicModel) -> None:
    """Plain least squares (the baseline) against the estimated weighting, on data sets whose
    depth scatters like the experiment's (0.1 µm in the image plane, 1.5 µm along the beam;
    an experiment's residuals: 0.06, 0.09, 1.41 µm), 50 configurations, 8 seeds."""
    errs = {w: [] for w in WEIGHTINGS[::-1]}
    for seed in range(8):
        q = synthetic_dataset(true, 50, seed=100 + seed, xy_noise=0.1e-6, z_noise=1.5e-6)
        for w in errs:
            errs[w].append(open_loop_error(PointLinkSolver(nominal, weighting=w)
                                           .solve(q, folds=0).model, true) * 1e6)
    print('\n| weighting (depth 1.5 µm, image 0.1 µm) | open-loop max µm, mean | worst |')
    print('|---|---|---|')
    for w, e in errs.items():
        print(f'| {w} | {np.mean(e):.3f} | {np.max(e):.3f} |')
    ratio = np.mean(errs['none']) / np.mean(errs['estimated'])
    print(f'ratio none / estimated (mean): {ratio:.2f}')


def designs(nominal: KinematicModel, true: KinematicModel) -> None:
    """The acquisition's design (calibration_node.acquisition.design_orientations): the
    Lissajous path against a Latin hypercube in nearest-neighbour order, 50 configurations,
    centring error 0.1 µm in the image plane and 5 µm along the beam (depth from focus), 3
    seeds of that error; and the step between consecutive configurations."""
    print('\n| design | open-loop max µm (3 seeds) | mean step ° | largest step ° |')
    print('|---|---|---|---|')
    for kind in ('lissajous', 'random'):
        errs = []
        for seed in range(3):
            th = design_orientations(50, PAPER_RANGES, seed, kind=kind)
            q = synthetic_dataset(true, 50, seed + 10, xy_noise=0.1e-6, z_noise=5e-6,
                                  orientations=th)
            errs.append(open_loop_error(PointLinkSolver(nominal).solve(q, folds=0).model,
                                        true) * 1e6)
        steps = np.degrees(np.abs(np.diff(np.vstack([np.zeros(3), th]), axis=0)).max(axis=1))
        print(f'| {kind} | {", ".join(f"{e:.1f}" for e in errs)} | {steps.mean():.2f} | '
              f'{steps.max():.2f} |')


if __name__ == '__main__':
    sys.exit(main())
