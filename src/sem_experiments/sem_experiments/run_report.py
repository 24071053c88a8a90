"""The plots of a recorded run, from its bag alone (ROS-free: ``sem_core.bag``, matplotlib).

``RunSeries.from_bag`` reads, in one pass, what a report shows of a run: the focus
(``/autofocus/status`` sharpness, ``/sem/state`` working distance, ``/autofocus/depth``
and ``/autofocus/depth_fit``, and in simulation ``/sim/sem_truth``'s best-focus WD), the
visual servo's error (``/visual_servo/error``) and a few evenly spaced SEM frames. Times are
ROS time (the stamp of stamped messages; for the unstamped status, its reception time mapped
through the recorded ``/clock`` when there is one), from the first frame.
``write_run_plots`` draws ``focus.png``, ``servo_error.png`` and ``frames.png``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sem_core.bag import BagReader, deserialize
from sem_core.image import image_to_array

__all__ = ['RunSeries', 'header_seconds', 'named', 'report_dir', 'run_plot_sections',
           'write_experiment_report', 'write_run_plots']

TOPICS = ('/clock', '/autofocus/status', '/sem/state', '/autofocus/depth',
          '/autofocus/depth_fit', '/sim/sem_truth', '/visual_servo/error', '/sem/image')


def report_dir(out: Path) -> Path:
    """An experiment's report directory, ``<out>/report`` (made)."""
    rep = out / 'report'
    rep.mkdir(parents=True, exist_ok=True)
    return rep


def write_experiment_report(out: Path, title: str, lines: list[str]) -> Path:
    """Every experiment's ``report/experiment.md``: ``# <title>: <run name>``, then the
    experiment's own Markdown ``lines`` (its tables, figures and plot sections)."""
    path = report_dir(out) / 'experiment.md'
    path.write_text('\n'.join([f'# {title}: {out.name}', '', *lines]))
    return path


def header_seconds(msg) -> float:
    """A stamped message's header time [s]."""
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def named(msg, key: str) -> float:
    """The value of ``key`` in a JointState-style message (names, positions); NaN if absent."""
    try:
        return float(msg.position[list(msg.name).index(key)])
    except (ValueError, IndexError):
        return float('nan')


@dataclass
class RunSeries:
    sharpness: list[tuple[float, float]] = field(default_factory=list)    # (t, s)
    wd: list[tuple[float, float]] = field(default_factory=list)           # (t, m)
    depth: list[tuple[float, float]] = field(default_factory=list)
    depth_fit: list[tuple[float, float]] = field(default_factory=list)
    best_focus: list[tuple[float, float]] = field(default_factory=list)   # simulation truth
    servo: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, x, y, z
    frames: list[tuple[float, np.ndarray]] = field(default_factory=list)
    t0: float = 0.0

    @classmethod
    def from_bag(cls, bag: Path, n_frames: int = 6) -> RunSeries:
        out = cls()
        with BagReader(bag) as reader:
            counts = {t.name: t.count for t in reader.topics()}
            n_img = counts.get('/sem/image', 0)
            pick = set(np.linspace(0, n_img - 1, n_frames).round().astype(int)) \
                if n_img else set()
            clock: list[tuple[int, float]] = []
            status: list[tuple[int, float]] = []
            k_img = 0
            for m in reader.messages([t for t in TOPICS if t in counts]):
                if m.topic == '/sem/image':
                    if k_img in pick:
                        img = deserialize(m.data, m.msgtype)
                        out.frames.append((header_seconds(img), image_to_array(img)))
                    k_img += 1
                    continue
                msg = deserialize(m.data, m.msgtype)
                if m.topic == '/clock':
                    clock.append((m.stamp_ns, msg.clock.sec + msg.clock.nanosec * 1e-9))
                elif m.topic == '/autofocus/status':
                    v = {kv.key: kv.value for kv in msg.values}
                    try:
                        s = float(v.get('sharpness', 'nan'))
                    except ValueError:
                        continue
                    if np.isfinite(s):
                        status.append((m.stamp_ns, s))
                elif m.topic == '/sem/state':
                    out.wd.append((header_seconds(msg), named(msg, 'working_distance')))
                elif m.topic == '/sim/sem_truth':
                    out.best_focus.append((header_seconds(msg), named(msg, 'best_focus_wd')))
                elif m.topic == '/autofocus/depth':
                    out.depth.append((header_seconds(msg), float(msg.range)))
                elif m.topic == '/autofocus/depth_fit':
                    out.depth_fit.append((header_seconds(msg), float(msg.range)))
                elif m.topic == '/visual_servo/error':
                    e = msg.vector
                    out.servo.append((header_seconds(msg), e.x, e.y, e.z))
        if status:
            ns = np.array([s[0] for s in status], dtype=float)
            if len(clock) >= 2:       # reception time (the recorder's clock) → ROS time
                cn = np.array([c[0] for c in clock], dtype=float)
                ct = np.array([c[1] for c in clock])
                t = np.interp(ns, cn, ct)
                rate = (ct[-1] - ct[0]) / (cn[-1] - cn[0]) if cn[-1] > cn[0] else 0.0
                t = np.where(ns > cn[-1], ct[-1] + (ns - cn[-1]) * rate, t)  # beyond: extend
                t = np.where(ns < cn[0], ct[0] - (cn[0] - ns) * rate, t)
            else:
                t = ns * 1e-9
            out.sharpness = list(zip(t.tolist(), [s[1] for s in status], strict=True))
        starts = [s[0][0] for s in (out.wd, out.servo, out.sharpness) if s]
        out.t0 = min(starts) if starts else 0.0
        return out


def _xy(series, k: int = 1, t0: float = 0.0, scale: float = 1.0):
    a = np.array(series, dtype=float)
    if a.size == 0:
        return np.zeros(0), np.zeros(0)
    return a[:, 0] - t0, a[:, k] * scale


def run_plot_sections(bag: Path, rep: Path, sub: str = '') -> list[str]:
    """The run's plots from ``bag`` drawn into ``rep``/``sub``; the Markdown sections of a
    report in ``rep`` that show them (titled with ``sub`` when given)."""
    lines = []
    for title, name in write_run_plots(RunSeries.from_bag(bag), rep / sub if sub else rep):
        heading = f'{sub}: {title}' if sub else title
        lines += [f'## {heading}', '', f'![{title}]({sub + "/" if sub else ""}{name})', '']
    return lines


def write_run_plots(run: RunSeries, out_dir: Path) -> list[tuple[str, str]]:
    """The run's PNGs in ``out_dir``: [(title, file name)] of those drawn."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    drawn = []

    def save(fig, title: str, name: str) -> None:
        fig.tight_layout()
        fig.savefig(out_dir / name, dpi=110)
        plt.close(fig)
        drawn.append((title, name))
    if run.wd or run.sharpness:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        t, s = _xy(run.sharpness, t0=run.t0)
        ax1.plot(t, s, lw=0.6, color='tab:green')
        ax1.set_ylabel('sharpness (autofocus ROI)')
        ref = run.wd[0][1] if run.wd else 0.0
        for series, label, style in ((run.wd, 'commanded WD', dict(lw=0.5, color='0.6')),
                                     (run.depth, 'autofocus/depth', dict(lw=0.7)),
                                     (run.depth_fit, 'autofocus/depth_fit', dict(lw=0.9)),
                                     (run.best_focus, 'best focus (truth)',
                                      dict(lw=0.9, ls='--', color='k'))):
            if series:
                t, w = _xy(series, t0=run.t0)
                ax2.plot(t, (w - ref) * 1e6, label=label, **style)
        ax2.set_ylabel(f'WD − {ref * 1e3:.4f} mm [µm]')
        ax2.set_xlabel('time [s, ROS time]')
        ax2.legend(fontsize=8, loc='best')
        fig.suptitle('Focus over the run')
        save(fig, 'Sharpness and working distance', 'focus.png')
    if run.servo:
        a = np.array(run.servo)
        t = a[:, 0] - run.t0
        fig, ax = plt.subplots(figsize=(9, 4))
        ax.plot(t, np.hypot(a[:, 1], a[:, 2]) * 1e6, lw=0.6, label='image plane |x, y|')
        z = a[:, 3]
        if np.isfinite(z).any():
            ax.plot(t, z * 1e6, lw=0.6, label='depth z')
        ax.set_xlabel('time [s, ROS time]')
        ax.set_ylabel('visual-servo error [µm]')
        ax.legend(fontsize=8)
        ax.set_title('Visual-servo error (camera frame)')
        save(fig, 'Visual-servo error', 'servo_error.png')
    if run.frames:
        n = len(run.frames)
        cols = min(n, 3)
        rows = (n + cols - 1) // cols
        fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.4 * rows), squeeze=False)
        for ax in axes.ravel():
            ax.axis('off')
        for ax, (t, img) in zip(axes.ravel(), run.frames, strict=False):
            ax.imshow(img, cmap='gray', interpolation='nearest')
            ax.set_title(f't = {t - run.t0:.0f} s', fontsize=9)
        save(fig, 'Sample SEM frames', 'frames.png')
    return drawn
