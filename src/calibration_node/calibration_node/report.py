"""The calibration's reports (ROS-free): the solve's and the open-loop validation's, as Markdown
with their plots, written by calibration_node and sem-calibrate alike."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from calibration_node.point_link import CalibrationResult, _is_angle, _is_length
from calibration_node.validation import ValidationRun

__all__ = ['noise_lines', 'parameter_table', 'write_solve_report', 'write_validation']


def write_solve_report(res: CalibrationResult, directory: Path, dataset: str) -> None:
    """``report.md`` (figures, Table II style parameters) and ``residuals.png``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    idx = np.arange(len(res.residuals))
    ax.bar(idx[res.used], res.residuals[res.used] * 1e6, label='used')
    if (~res.used).any():
        ax.bar(idx[~res.used], res.residuals[~res.used] * 1e6, color='tab:red',
               label='rejected')
    ax.set_xlabel('configuration')
    ax.set_ylabel('‖x_c − p‖ [µm]')
    ax.set_title('point-link residuals, calibrated model')
    ax.legend()
    fig.tight_layout()
    fig.savefig(directory / 'residuals.png', dpi=100)
    plt.close(fig)
    ok = int(res.identifiable.sum())
    text = [
        '# Point-link calibration report', '',
        f'Data set: `{dataset}`, {len(res.used)} configurations, {int(res.used.sum())} used'
        f'{", rejected " + str(np.nonzero(~res.used)[0].tolist()) if (~res.used).any() else ""}.',
        f'Identifiable parameters: {ok} of {len(res.names)}; scaled condition number '
        f'{res.condition:.3g}. Solve time {res.seconds:.2f} s.', '',
        '| TCP spread (r.m.s. ‖x_c − mean‖) | µm |', '|---|---|',
        f'| nominal model | {res.nominal_spread * 1e6:.3f} |',
        f'| calibrated model | {res.spread * 1e6:.3f} |',
        f'| held-out (k-fold) | {res.holdout * 1e6:.3f} |', '',
        *noise_lines(res), parameter_table(res), '', '![residuals](residuals.png)', '']
    text += [f'Warning: {w}' for w in res.warnings]
    (directory / 'report.md').write_text('\n'.join(text) + '\n')


def noise_lines(res) -> list[str]:
    """The residuals' principal scatter and how they were weighed (Markdown lines)."""
    if res.weighting != 'estimated' or not np.all(np.isfinite(res.noise)):
        return [f'Residual weighting: {res.weighting}.', '']
    axes = ', '.join(f'{sd * 1e6:.3f} µm along ({", ".join(f"{c:+.2f}" for c in ax)})'
                     for sd, ax in zip(res.noise, res.noise_axes.T, strict=True))
    return ['Residual weighting: estimated (each direction by the inverse of the residuals\' '
            f'own scatter). Principal standard deviations, base frame: {axes}; the largest '
            'is along the beam when depth comes from focus.', '']


def parameter_table(res: CalibrationResult) -> str:
    """Markdown table in the style of the paper's Table II."""
    lines = ['| parameter | nominal | calibrated | σ | identifiable |', '|---|---|---|---|---|']
    for i, name in enumerate(res.names):
        unit = 'rad' if _is_angle(name) else 'm' if _is_length(name) else '1'
        sig = '' if math.isnan(res.sigma[i]) else f'{res.sigma[i]:.3g}'
        lines.append(f'| {name} [{unit}] | {res.nominal[i]:.6g} | {res.xi[i]:.6g} | {sig} | '
                     f'{"yes" if res.identifiable[i] else "no (nominal)"} |')
    return '\n'.join(lines)


def write_validation(runs: list[ValidationRun], directory: Path) -> None:
    """``validation.md``, ``open_loop_drift.png`` (like Fig. 6) and ``open_loop_drift.csv``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 3.8))
    rows = ['| model | max drift, truth [µm] | r.m.s. drift, truth [µm] | max drift, image '
            '[µm] | tracked frames | tracked for [s] |', '|---|---|---|---|---|---|']
    csv = ['model,source,t,drift_m']
    for k, run in enumerate(runs):
        colour = f'C{k}'
        t, d = run.truth_drift()
        ti, di = run.image_drift()
        if len(d):
            ax.plot(t - run.t0, d * 1e6, color=colour, label=f'{run.name}: truth')
        if len(di):
            ax.plot(ti - run.t0, di * 1e6, color=colour, ls='--', lw=1,
                    label=f'{run.name}: image')
        csv += [f'{run.name},truth,{a - run.t0:.4f},{b:.9g}' for a, b in zip(t, d, strict=True)]
        csv += [f'{run.name},image,{a - run.t0:.4f},{b:.9g}'
                for a, b in zip(ti, di, strict=True)]
        rows.append(f'| {run.name} | {_um(d.max()) if len(d) else "–"} | '
                    f'{_um(np.sqrt(np.mean(d ** 2))) if len(d) else "–"} | '
                    f'{_um(di.max()) if len(di) else "–"} | {len(di)} | '
                    f'{(ti[-1] - ti[0]) if len(ti) else 0.0:.1f} |')
    ax.set_yscale('log')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('drift of the object [µm]')
    ax.set_title('open-loop rotation about the object (cf. Fig. 6)')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(directory / 'open_loop_drift.png', dpi=100)
    plt.close(fig)
    (directory / 'open_loop_drift.csv').write_text('\n'.join(csv) + '\n')
    text = ['# Open-loop validation', '',
            'Sinusoidal rotation of the three revolute joints, the stages from each model\'s '
            'inverse kinematics; visual servo and autofocus off. Drift: distance from the start '
            '(truth: the simulated TCP in 3-D; image: the tracked object in the image plane, '
            'until it leaves the field).', '', *rows, '',
            '![open-loop drift](open_loop_drift.png)', '']
    (directory / 'validation.md').write_text('\n'.join(text))


def _um(v: float) -> str:
    return f'{v * 1e6:.2f}'
