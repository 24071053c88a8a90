"""sem-calibrate: point-link calibration from a data set, without any ROS process.

  sem-calibrate solve --dataset D.csv --nominal config/robot_nominal.yaml --out MODEL.yaml
                      [--report DIR] [--folds K] [--weighting W]
                      [--free-gains --known-length NAME=VALUE]

Exit 0 on success; exit 2 with one line on stderr, nothing written, for a missing file,
missing columns, a non-finite value, no or too few configurations, fewer than
``MIN_IDENTIFIABLE`` (6) identifiable parameters, a model file lacking a joint parameter, an
``--out`` that is a directory or in a missing one, a ``--report`` that is a file, negative
``--folds``. The report is written before the model: a model file means everything worked.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from calibration_node.point_link import (
    WEIGHTINGS,
    DatasetError,
    PointLinkSolver,
    calibrated_model,
    load_dataset,
    parse_known_length,
)
from calibration_node.report import write_solve_report
from sem_core.kinematics import KinematicModel, ModelError


def _bad_outputs(out: Path, report: Path | None) -> str | None:
    """Why the outputs cannot be written, before anything is solved or written."""
    if out.is_dir():
        return f'--out {out} is a directory: name the model file to write'
    if not out.parent.is_dir():
        return f'--out {out}: the directory {out.parent} does not exist'
    if report is not None and report.exists() and not report.is_dir():
        return f'--report {report} is a file: name a directory for the report'
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='sem-calibrate', description=__doc__.split('\n')[0])
    sub = ap.add_subparsers(dest='command', required=True)
    s = sub.add_parser('solve', help='calibrate from a point-link data set')
    s.add_argument('--dataset', required=True, help='CSV with columns j1..j6 (SI units)')
    s.add_argument('--nominal', required=True, help='nominal model YAML')
    s.add_argument('--out', required=True, help='calibrated model YAML to write')
    s.add_argument('--report', help='directory for report.md and residuals.png')
    s.add_argument('--folds', type=int, default=5, help='k-fold validation (0: none)')
    s.add_argument('--weighting', choices=WEIGHTINGS, default='estimated',
                   help='residual weighting: estimated (by the residuals\' own 3 × 3 '
                        'covariance; default) or none (plain least squares)')
    s.add_argument('--free-gains', action='store_true',
                   help='calibrate the stage gains too (needs --known-length)')
    s.add_argument('--known-length', default='', metavar='NAME=VALUE',
                   help='a length parameter of the model known from elsewhere, in metres '
                        '(e.g. tool.y=-6.3e-3): kept at that value, it fixes the scale')
    a = ap.parse_args(argv)
    bad = _bad_outputs(Path(a.out), Path(a.report) if a.report else None)
    if a.folds < 0:
        bad = bad or f'--folds {a.folds}: must be 0 (none) or a number of folds'
    if bad:
        print(f'sem-calibrate: {bad}', file=sys.stderr)
        return 2
    try:
        nominal = KinematicModel.load(a.nominal)
        q = load_dataset(a.dataset, nominal.names)
        solver = PointLinkSolver(nominal, weighting=a.weighting, free_gains=a.free_gains,
                                 known_length=parse_known_length(a.known_length))
        res = solver.solve(q, folds=a.folds)
    except (DatasetError, ModelError, ValueError, OSError) as exc:
        print(f'sem-calibrate: {exc}', file=sys.stderr)
        return 2
    for w in res.warnings:
        print(f'sem-calibrate: warning: {w}')
    model = calibrated_model(res)
    try:                               # the report first: the model only when it is written
        if a.report:
            write_solve_report(res, Path(a.report), a.dataset)
        model.save(a.out, f'Calibrated by point-link from {a.dataset} ({int(res.used.sum())} '
                          f'configurations); base frame and p as in the nominal model.')
    except OSError as exc:
        print(f'sem-calibrate: cannot write {exc.filename or a.out}: '
              f'{exc.strerror or exc}', file=sys.stderr)
        return 2
    print(f'{int(res.identifiable.sum())} of {len(res.names)} parameters identifiable; TCP '
          f'spread {res.nominal_spread * 1e6:.2f} µm nominal -> {res.spread * 1e6:.3f} µm '
          f'calibrated, held-out {res.holdout * 1e6:.3f} µm; {res.seconds:.2f} s -> {a.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
