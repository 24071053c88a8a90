"""The plots of a recorded run, from its bag alone (ROS-free: ``sem_core.bag``, matplotlib).

``RunSeries.from_bag`` reads, in one pass, what a report shows of a run: the focus
(``/autofocus/status`` sharpness, ``/sem/state`` working distance, ``/autofocus/depth``
and ``/autofocus/depth_fit``, and in simulation ``/sim/sem_truth``'s best-focus WD), the
visual servo's error (``/visual_servo/error``) and a few evenly spaced SEM frames. Times are
ROS time (the stamp of stamped messages; for the unstamped status, its reception time mapped
through the recorded ``/clock`` when there is one), from the first frame after the clock
started: a message stamped 0 (ROS time before the first ``/clock``, under ``use_sim_time``)
carries no time and is left out. ``write_run_plots`` draws ``focus.png`` (the working distance
around the run's final in-focus one, in µm, on the scale of the run's last half; with the
whole run in mm below when it came from farther), ``servo_error.png`` and ``frames.png``
(each with a scale bar from its state's pixel size). ``write_failure_report`` is the report
of a run that stopped: what ran, where it stopped, why, and the plots of what it recorded.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sem_core.bag import BagReader, deserialize
from sem_core.image import image_to_array, scale_bar

__all__ = ['RunSeries', 'header_seconds', 'named', 'report_dir', 'run_plot_sections',
           'write_experiment_report', 'write_failure_report', 'write_run_plots']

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
    pixel_size: dict[float, float] = field(default_factory=dict)   # by the frame's stamp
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
                    out.pixel_size[header_seconds(msg)] = named(msg, 'pixel_size')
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
        out._drop_unstarted()
        starts = [s[0][0] for s in (out.wd, out.servo, out.sharpness, out.frames) if s]
        out.t0 = min(starts) if starts else 0.0
        return out

    def pixel_size_at(self, t: float) -> float:
        """The pixel size [m] of the frame stamped ``t``: its state's, else the nearest
        state's (a frame whose state the recorder missed); NaN without any."""
        if t in self.pixel_size:
            return self.pixel_size[t]
        if not self.pixel_size:
            return float('nan')
        return self.pixel_size[min(self.pixel_size, key=lambda s: abs(s - t))]

    def _drop_unstarted(self) -> None:
        """Leave out what was stamped before the clock started (ROS time 0 under
        ``use_sim_time``): such a first frame made a report's time axis run to 1.8·10⁹ s."""
        if not any(t > 0 for series in (self.wd, self.sharpness, self.servo, self.frames)
                   for t, *_ in series):
            return
        for name in ('sharpness', 'wd', 'depth', 'depth_fit', 'best_focus', 'servo', 'frames'):
            setattr(self, name, [e for e in getattr(self, name) if e[0] > 0])


def _wd_window(run: RunSeries, ref: float) -> tuple[float, float, bool]:
    """The WD panel's limits [µm from ``ref``]: the range of the commanded WD over the last
    quarter of its moves (at least three; the final approach of an autofocus, the dither of
    tracking) and of the truth's best focus since, padded, at least ±2 µm; and whether other
    samples fall outside them (the whole run is then drawn in mm below)."""
    t, w = _xy(run.wd, t0=run.t0)
    d = (w - ref) * 1e6
    if d.size == 0:
        return -2.0, 2.0, False
    moves = np.flatnonzero(np.diff(d) != 0) + 1
    first = int(moves[-max(3, len(moves) // 4):][0]) - 1 if len(moves) else 0
    late = d[max(first, 0):]
    bt, bw = _xy(run.best_focus, t0=run.t0)
    if bw.size:
        late = np.concatenate([late, (bw[bt >= t[max(first, 0)]] - ref) * 1e6])
    lo, hi = float(np.min(late)), float(np.max(late))
    pad = max(0.15 * (hi - lo), 1.0)
    lo, hi = min(lo - pad, -2.0), max(hi + pad, 2.0)
    return lo, hi, bool(np.any((d < lo) | (d > hi)))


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


def write_failure_report(out: Path, title: str, said: list[str], error: str,
                         measured: dict) -> Path:
    """The report of a run that stopped: what ran (its progress lines), where it stopped
    (the last of them before the error), why (``error``), the figures it had measured, and
    the plots of every bag it recorded that can be read (a bag its recorder left open is
    read as far as its chunks go)."""
    rep = report_dir(out)
    steps = [line for line in said if error not in line]      # not the line saying why
    lines = ['**The run stopped before its end.**', '', f'- why: {error}',
             f'- where: {steps[-1] if steps else "before its first step"}', '']
    if measured:
        lines += ['| measured before it stopped | |', '|---|---|']
        lines += [f'| {k} | {v} |' for k, v in sorted(measured.items())]
        lines.append('')
    lines += ['## What ran', '', '```', *said, '```', '']
    for bag in sorted(p for p in out.rglob('*') if p.is_dir() and
                      any(q.suffix == '.mcap' for q in p.iterdir())):
        try:
            lines += run_plot_sections(bag, rep, bag.relative_to(out).as_posix())
        except Exception as exc:                    # a damaged bag: say so, keep the rest
            lines += [f'## {bag.relative_to(out)}', '', f'not readable: {exc}', '']
    return write_experiment_report(out, f'{title} (FAILED)', lines)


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
        # around the final in-focus WD (the last depth estimate; without one, the last
        # commanded WD), in µm, on the scale of the run's last half: a run from far away
        # spanned ±8 mm there, and its µm-scale convergence was a flat line
        last = run.depth_fit or run.depth or run.wd
        ref = last[-1][1] if last else 0.0
        lo, hi, off_scale = _wd_window(run, ref)
        rows = 3 if off_scale else 2                # came from farther: the whole run, mm
        fig, axes = plt.subplots(rows, 1, figsize=(9, 6 + 2 * (rows - 2)), sharex=True,
                                 gridspec_kw={'height_ratios': [1, 1.3, 0.6][:rows]})
        ax1, ax2 = axes[0], axes[1]
        t, s = _xy(run.sharpness, t0=run.t0)
        ax1.plot(t, s, lw=0.6, color='tab:green')
        ax1.set_ylabel('sharpness (autofocus ROI)')
        lines = ((run.wd, 'commanded WD', dict(lw=0.5, color='0.6')),
                 (run.depth, 'autofocus/depth', dict(lw=0.7)),
                 (run.depth_fit, 'autofocus/depth_fit', dict(lw=0.9)),
                 (run.best_focus, 'best focus (truth)', dict(lw=0.9, ls='--', color='k')))
        for series, label, style in lines:
            if series:
                t, w = _xy(series, t0=run.t0)
                ax2.plot(t, (w - ref) * 1e6, label=label, **style)
        ax2.set_ylim(lo, hi)
        ax2.set_ylabel(f'WD − {ref * 1e3:.4f} mm [µm]')
        ax2.legend(fontsize=8, loc='best')
        if off_scale:
            t, w = _xy(run.wd, t0=run.t0)
            axes[2].plot(t, w * 1e3, lw=0.5, color='0.4')
            axes[2].set_ylabel('WD, the whole run [mm]', fontsize=8)
        axes[-1].set_xlabel('time [s from the first frame]')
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
        ax.set_xlabel('time [s from the first frame]')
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
            bar = scale_bar(run.pixel_size_at(t), img.shape[1])
            if bar is not None:                    # the frame's own pixel size
                h = img.shape[0]
                x0, y0 = 0.05 * img.shape[1], 0.93 * h
                ax.plot([x0, x0 + bar['pixels']], [y0, y0], color='white', lw=3,
                        solid_capstyle='butt')
                ax.text(x0, y0 - 0.03 * h, bar['label'], color='white', fontsize=8)
        save(fig, 'Sample SEM frames', 'frames.png')
    return drawn
