"""Open-loop validation records (ROS-free): the object's drift during the sinusoidal rotation.

A ``ValidationRun`` collects, from the start of the motion, the object's image position
(tracking, converted to metres with the pixel size) and, in simulation, the true TCP position;
drift is the distance from the first sample. ``write_validation`` plots the runs like Fig. 6
of the calibration paper (drift in µm over time, one line per model) and writes their figures
as Markdown and CSV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ['ValidationRun', 'write_validation']


@dataclass
class ValidationRun:
    name: str
    t0: float
    images: list[tuple[float, np.ndarray]] = field(default_factory=list)
    truths: list[tuple[float, np.ndarray]] = field(default_factory=list)
    lo: np.ndarray | None = None            # revolute joint extremes seen during the run
    hi: np.ndarray | None = None

    def joints(self, q: np.ndarray) -> None:
        r = np.asarray(q[3:], dtype=float)
        self.lo = r if self.lo is None else np.minimum(self.lo, r)
        self.hi = r if self.hi is None else np.maximum(self.hi, r)

    def revolute_span(self) -> float:
        """The largest peak-to-peak motion of a revolute joint during the run [rad]."""
        return 0.0 if self.lo is None else float(np.max(self.hi - self.lo))

    def image(self, t: float, xy: np.ndarray) -> None:
        if t >= self.t0:
            self.images.append((t, np.asarray(xy, dtype=float)))

    def truth(self, t: float, p: np.ndarray) -> None:
        if t >= self.t0:
            self.truths.append((t, np.asarray(p, dtype=float)))

    @staticmethod
    def _drift(samples) -> tuple[np.ndarray, np.ndarray]:
        if not samples:
            return np.zeros(0), np.zeros(0)
        t = np.array([s[0] for s in samples])
        x = np.array([s[1] for s in samples])
        return t, np.linalg.norm(x - x[0], axis=1)

    def truth_drift(self):
        return self._drift(self.truths)

    def image_drift(self):
        return self._drift(self.images)

    def max_error(self) -> float:
        """Largest drift [m]: the truth's where there is one, else the image's."""
        _, d = self.truth_drift() if self.truths else self.image_drift()
        return float(d.max()) if len(d) else math.nan

    def summary(self) -> str:
        _, d = self.truth_drift()
        ti, di = self.image_drift()
        parts = []
        if len(d):
            parts.append(f'true TCP drift max {d.max() * 1e6:.2f} µm, r.m.s. '
                         f'{np.sqrt(np.mean(d ** 2)) * 1e6:.2f} µm ({len(d)} poses)')
        if len(di):
            parts.append(f'image drift max {di.max() * 1e6:.2f} µm over {len(di)} tracked '
                         f'frames ({ti[-1] - ti[0]:.1f} s)')
        return '; '.join(parts) or 'no samples'


def write_validation(runs: list[ValidationRun], directory: Path) -> None:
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
