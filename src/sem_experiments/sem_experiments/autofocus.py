"""The ``autofocus`` experiment: global autofocus on the simulated SEM, each law against the
iterative search (the autofocus paper's comparison), over ROS.

Starts ``sem_clock``, ``sem_camera_node`` (the particle sample at ×9000, 256², 180 ns) and
``autofocus_node`` on simulated time, and the recorder (ROS time). For each law of ``--laws``
and each start of ``--starts`` (offsets from the best focus, m; Adam, a local law, starts at a
tenth of them) it sets ``method``, puts the column at the start, calls ``/autofocus/run``,
waits for ``converged`` or ``failed`` and reads from ``/sim/sem_truth`` where the lens then
focuses against the best focus. The output holds the bag, ``summary.json`` (per run and per
law: frames, simulated seconds, focus error) and ``report/experiment.md`` (the table and the
run's plots).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from sem_core.bag import BagError
from sem_core.optics import depth_of_field_of_pixel
from sem_experiments import ExperimentFailed
from sem_experiments.run_report import (
    named,
    report_dir,
    run_plot_sections,
    write_experiment_report,
)
from sem_experiments.steps import (
    autofocus_job,
    number,
    set_params,
    start_recorder,
    stop_recorder,
    truth_at_wd,
)
from sem_ros.graph import Graph, WaitTimeout

LAWS = ('servo', 'search', 'model', 'adam')
SIZE, DWELL, MAG = 256, 180e-9, 9000.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--laws', nargs='+', choices=LAWS, default=list(LAWS))
    parser.add_argument('--starts', nargs='+', type=float, default=[-400e-6, 300e-6],
                        help='start offsets from the best focus [m] (Adam: a tenth)')
    parser.add_argument('--real-time-factor', type=float, default=2.0)


def run(args, out: Path, say) -> dict:
    t_start = time.monotonic()
    runs = []
    with Graph(out / 'logs') as graph:
        truth = graph.probe.subscribe('/sim/sem_truth', JointState)
        state = graph.probe.subscribe('/sem/state', JointState)
        af = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
        sim = ('-p', 'use_sim_time:=true')
        graph.start_node('sem_clock', '-p', f'real_time_factor:={args.real_time_factor}')
        graph.start_node('sem_camera_node', *sim, '-p', 'scene:=particles',
                         '-p', f'magnification:={MAG}', '-p', f'width:={SIZE}',
                         '-p', f'height:={SIZE}', '-p', f'dwell_time:={DWELL}')
        graph.start_node('autofocus_node', *sim)
        try:
            truth.wait_count(3, timeout=60)
            af.wait(timeout=30, what='autofocus status')
        except WaitTimeout as exc:
            raise ExperimentFailed(f'the graph did not start: {exc}') from None
        best = named(truth.last, 'best_focus_wd')
        s = state.last
        dof = depth_of_field_of_pixel(named(s, 'pixel_size'), best, named(s, 'aperture'))
        say(f'particles at ×{MAG:g}, {SIZE}²: best focus {best * 1e3:.4f} mm, DOF '
            f'{dof * 1e6:.1f} µm')
        wd_pub = graph.probe.publisher('/sem/working_distance_cmd', Float64)
        graph.probe.wait_for_subscriber('/sem/working_distance_cmd', timeout=30)
        rec = start_recorder(graph, out / 'bag', ['/sem/image', '/sem/state', '/sim/sem_truth',
                                                  '/autofocus/status', '/autofocus/depth'])
        for law in args.laws:
            set_params(graph, '/autofocus_node', method=law)
            for offset in args.starts:
                start = best + (offset / 10 if law == 'adam' else offset)
                runs.append(one_run(graph, state, truth, af, wd_pub, law, start, best, dof,
                                    say))
        stop_recorder(rec, 'autofocus')
    per_law = {}
    for law in args.laws:
        rs = [r for r in runs if r['law'] == law]
        err = np.array([abs(r['error_m']) for r in rs])
        per_law[law] = {'converged': sum(r['status'] == 'converged' for r in rs),
                        'runs': len(rs), 'frames_mean': float(np.mean([r['frames'] for r in rs])),
                        'seconds_mean': float(np.mean([r['seconds'] for r in rs])),
                        'abs_error_max_m': float(err.max())}
    summary = {'best_focus_wd_m': best, 'dof_m': dof, 'runs': runs, 'laws': per_law,
               'wall_s': round(time.monotonic() - t_start, 1), 'bag': str(out / 'bag')}
    try:
        summary['report'] = str(write_report(out, summary))
    except BagError as exc:
        raise ExperimentFailed(f'report: {exc}') from None
    search = per_law.get('search')
    for law, v in per_law.items():
        ratio = (f'; {v["frames_mean"] / search["frames_mean"]:.2f}× the search\'s frames'
                 if search and law != 'search' else '')
        say(f'{law}: {v["converged"]}/{v["runs"]} converged, {v["frames_mean"]:.1f} frames, '
            f'{v["seconds_mean"]:.2f} s, |error| ≤ {v["abs_error_max_m"] * 1e6:.2f} µm{ratio}')
    return summary


def one_run(graph, state, truth, af, wd_pub, law, start, best, dof, say) -> dict:
    n0 = len(state)
    wd_pub.publish(Float64(data=float(start)))
    try:
        state.wait(lambda m: abs(named(m, 'working_distance') - start) < 1e-9, since=n0,
                   timeout=30, what=f'the start WD {start * 1e3:.4f} mm')
    except WaitTimeout as exc:
        raise ExperimentFailed(str(exc)) from None
    n1 = len(state)
    msg = autofocus_job(graph, af, f'{law} autofocus')
    frames = int(number(msg, 'frames'))
    at = number(msg, 'result') if msg.message == 'converged' else start
    try:
        t = truth_at_wd(state, truth, at, since=n1)     # a frame scanned at the result
    except WaitTimeout as exc:
        raise ExperimentFailed(str(exc)) from None
    err = named(t, 'lens_wd') - named(t, 'best_focus_wd')
    period = SIZE * SIZE * DWELL                    # scan time of a frame (flyback aside)
    r = {'law': law, 'start_offset_m': start - best, 'status': msg.message, 'frames': frames,
         'seconds': frames * period, 'error_m': err}
    say(f'{law} from {(start - best) * 1e6:+.0f} µm: {msg.message} in {frames} frames, lens '
        f'{err * 1e6:+.2f} µm from best focus (DOF/4 {dof / 4 * 1e6:.2f} µm)')
    return r


def write_report(out: Path, s: dict) -> Path:
    rep = report_dir(out)
    lines = [f'Particles at ×{MAG:g}, {SIZE}² at {DWELL * 1e9:.0f} ns; best focus '
             f'{s["best_focus_wd_m"] * 1e3:.4f} mm, DOF {s["dof_m"] * 1e6:.1f} µm.', '',
             '| law | start µm | result | frames | scan s | lens − best focus µm |',
             '|---|---|---|---|---|---|']
    for r in s['runs']:
        lines.append(f'| {r["law"]} | {r["start_offset_m"] * 1e6:+.0f} | {r["status"]} | '
                     f'{r["frames"]} | {r["seconds"]:.2f} | {r["error_m"] * 1e6:+.2f} |')
    lines.append('')
    lines += run_plot_sections(out / 'bag', rep)
    return write_experiment_report(out, 'Autofocus experiment', lines)

