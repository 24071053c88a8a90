"""The ``topography`` experiment: depth from focus over the frame (the autofocus paper's
Tables IV–VI) through ``/autofocus/topography`` on the simulated SEM.

Two graphs one after the other (``sem_clock``, ``sem_camera_node``, ``autofocus_node`` on
simulated time, the recorder): the step sample at ×3800 (512², 32-px windows, a sweep from
9.05 to 9.65 mm by DOF/6), whose step heights are compared with the scene's 454.7, 503.5 and
515.3 µm; then the inclined plane at ×5300 (``--angle``, default 27.13°), whose fitted
inclination is compared with the scene's. Output: one bag per sample, ``summary.json``, and
``report/experiment.md`` with the tables and each sample's depth map and sample frames.
"""

from __future__ import annotations

import argparse
import ast
import math
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import Image

from sem_core.bag import BagError
from sem_core.image import image_to_array
from sem_experiments import ExperimentFailed
from sem_experiments.run_report import report_dir, run_plot_sections, write_experiment_report
from sem_experiments.steps import (
    Progress,
    autofocus_job,
    number,
    start_recorder,
    stop_recorder,
    values,
)
from sem_ros.graph import Graph, WaitTimeout

STEPS = (454.7e-6, 503.5e-6, 515.3e-6)          # config/scenes/steps.yaml
SIZE, DWELL = 512, 180e-9


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--angle', type=float, default=27.13,
                        help='inclination of the inclined plane [degrees] (paper: 27.13, '
                             '45.19, 58.70, 69.31)')
    parser.add_argument('--real-time-factor', type=float, default=2.0)


def dof(mag: float, wd: float = 9.6e-3, aperture: float = 100e-6) -> float:
    """The simulator's depth of field at 512² (4 pixels × WD / aperture)."""
    return 4 * 0.29 / (mag * SIZE) * wd / aperture


def sweep(out: Path, name: str, camera: list[str], autofocus: list[str], rtf: float,
          say) -> tuple[dict, np.ndarray | None]:
    """One topography sweep on its own graph: the status values at the end and the map."""
    sim = ('-p', 'use_sim_time:=true')
    with Graph(out / 'logs' / name) as graph:
        af = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
        maps = graph.probe.subscribe('/autofocus/depth_map', Image)
        graph.start_node('sem_clock', '-p', f'real_time_factor:={rtf}')
        graph.start_node('sem_camera_node', *sim, '-p', f'width:={SIZE}',
                         '-p', f'height:={SIZE}', '-p', f'dwell_time:={DWELL}', *camera)
        graph.start_node('autofocus_node', *sim, *autofocus)
        try:
            af.wait(lambda m: math.isfinite(number(m, 'working_distance')), timeout=60,
                    what='autofocus frames')
        except WaitTimeout as exc:
            raise ExperimentFailed(f'{name}: the graph did not start: {exc}') from None
        rec = start_recorder(graph, out / f'bag_{name}', [
            '/sem/image', '/sem/state', '/sim/sem_truth', '/autofocus/status',
            '/autofocus/depth_map'], name=f'recorder_{name}')
        say(f'{name}: topography sweep')
        msg = autofocus_job(graph, af, f'{name} topography', '/autofocus/topography', 900,
                            Progress(say, f'{name} topography'))
        if msg.message != 'converged':
            raise ExperimentFailed(f'{name} topography: {msg.message}')
        try:
            maps.wait(timeout=10, what='the depth map')
            dmap = np.array(image_to_array(maps.last), dtype=float)
        except WaitTimeout:
            dmap = None
        time.sleep(1.0)
        stop_recorder(rec, name)
    return values(msg), dmap


def run(args, out: Path, say) -> dict:
    t0 = time.monotonic()
    d38 = dof(3800.0)
    v, steps_map = sweep(out, 'steps', ['-p', 'scene:=steps', '-p', 'magnification:=3800.0'],
                         ['-p', 'topography_range:=[9.05e-3, 9.65e-3]',
                          '-p', f'topography_step:={d38 / 6!r}',
                          '-p', 'topography_window:=[32, 32]'], args.real_time_factor, say)
    heights = sorted(ast.literal_eval(v.get('step_heights', '[]')))
    if len(heights) == len(STEPS):        # one level per step: in order of depth
        found = dict(zip(STEPS, heights, strict=True))
    else:                                 # levels missing or extra: the nearest one
        found = {t: min(heights, key=lambda h, t=t: abs(h - t)) if heights else math.nan
                 for t in STEPS}
    steps = [{'true_m': t, 'measured_m': h, 'error_m': h - t} for t, h in found.items()]
    for s in steps:
        say(f'step {s["true_m"] * 1e6:.1f} µm: measured {s["measured_m"] * 1e6:.1f} µm '
            f'({s["error_m"] * 1e6:+.1f})')
    a = math.radians(args.angle)
    d53 = dof(5300.0)
    span = 256 * 0.29 / (5300 * SIZE) * math.tan(a) + 2 * d53
    v2, plane_map = sweep(out, 'inclined', ['-p', 'scene:=inclined', '-p',
                                            'magnification:=5300.0', '-p',
                                            f'scene_args:=inclination={a!r}'],
                          ['-p', f'topography_range:=[{9.6e-3 - span!r}, {9.6e-3 + span!r}]',
                           '-p', f'topography_step:={d53 / 6!r}'], args.real_time_factor, say)
    got = math.degrees(float(v2.get('inclination', 'nan')))
    say(f'inclined plane {args.angle}°: measured {got:.3f}° ({got - args.angle:+.3f}°)')
    summary = {'steps': steps, 'step_heights_m': heights,
               'levels': len(ast.literal_eval(v.get('levels', '[]'))),
               'inclination_true_deg': args.angle, 'inclination_measured_deg': got,
               'inclination_error_deg': got - args.angle,
               'plane_rmse_m': float(v2.get('plane_rmse', 'nan')),
               'wall_s': round(time.monotonic() - t0, 1)}
    try:
        summary['report'] = str(write_report(out, summary, {'steps': steps_map,
                                                            'inclined': plane_map}))
    except BagError as exc:
        raise ExperimentFailed(f'report: {exc}') from None
    return summary


def write_report(out: Path, s: dict, maps: dict) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    rep = report_dir(out)
    lines = ['| step | true µm | measured µm | error µm |', '|---|---|---|---|']
    for k, st in enumerate(s['steps'], 1):
        lines.append(f'| {k} | {st["true_m"] * 1e6:.1f} | {st["measured_m"] * 1e6:.1f} | '
                     f'{st["error_m"] * 1e6:+.1f} |')
    lines += ['', f'Inclined plane: true {s["inclination_true_deg"]}°, measured '
              f'{s["inclination_measured_deg"]:.3f}° (plane r.m.s. '
              f'{s["plane_rmse_m"] * 1e6:.2f} µm).', '']
    for name, dmap in maps.items():
        if dmap is not None:
            fig, ax = plt.subplots(figsize=(5, 4.2))
            im = ax.imshow((dmap - np.nanmin(dmap)) * 1e6, cmap='viridis')
            fig.colorbar(im, ax=ax, label='depth below the shallowest window [µm]')
            ax.set_title(f'{name}: depth map')
            fig.tight_layout()
            fig.savefig(rep / f'depth_map_{name}.png', dpi=100)
            plt.close(fig)
            lines += [f'## Depth map: {name}', '', f'![{name}](depth_map_{name}.png)', '']
        lines += run_plot_sections(out / f'bag_{name}', rep, name)
    return write_experiment_report(out, 'Topography experiment', lines)
