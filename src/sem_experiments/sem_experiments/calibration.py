"""The ``calibration`` experiment: the point-link calibration paper end to end, simulated.

Starts the simulation clock and the five nodes (scripts/run_node.sh, the node defaults plus
``config/calibration_experiment/<node>.yaml``, simulated time at ``--real-time-factor``),
then: global autofocus on the sphere; autofocus tracking in an ROI on it and the visual
servo's reference (both by ``/calibration/acquire``); the point-link acquisition of
``--configurations`` orientations (recorded as a bag); the solve; the open-loop validation
with the nominal and the calibrated model; every process stopped. Progress is printed as it
goes; the output directory gets the bag, the data set, the calibrated model, the reports and
``summary.json``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import yaml
from diagnostic_msgs.msg import DiagnosticStatus

from sem_core.bag import BagError
from sem_experiments import ExperimentFailed
from sem_experiments.run_report import report_dir, run_plot_sections, write_experiment_report
from sem_experiments.steps import autofocus_job, call, number, set_params, values, wait_state
from sem_ros.graph import Graph, Inbox, WaitTimeout

STAGES = ('focus', 'acquire', 'solve', 'validate')
NODES = {'robot_driver_node': '/robot/status', 'sem_camera_node': '/sem/status',
         'autofocus_node': '/autofocus/status', 'visual_servo_node': '/visual_servo/status',
         'calibration_node': '/calibration/status'}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--configurations', type=int, default=50,
                        help='point-link configurations to acquire (default 50)')
    parser.add_argument('--real-time-factor', type=float, default=6.0,
                        help='simulated seconds per wall second (default 6; the clock '
                             'waits for the camera, tracker and robot when the machine '
                             'cannot keep up)')
    parser.add_argument('--stop-after', choices=STAGES, default='validate',
                        help='last stage to run (default: all)')


def start_graph(graph: Graph, out: Path, n_configurations: int, rtf: float,
                extra: dict[str, list[str]] | None = None) -> dict[str, Inbox]:
    """The calibration graph on simulated time; the status inbox of every node."""
    params = graph.root / 'config' / 'calibration_experiment'
    extra = extra or {}
    inboxes = {n: graph.probe.subscribe(t, DiagnosticStatus, latched=True)
               for n, t in NODES.items()}
    graph.start_node('sem_clock', '--params-file', str(params / 'sem_clock.yaml'),
                     '-p', f'real_time_factor:={rtf}')
    args = {
        'calibration_node': ['-p', f'n_configurations:={n_configurations}',
                             '-p', f'dataset_file:={out / "point_link.csv"}',
                             '-p', f'model_file:={out / "robot_calibrated.yaml"}',
                             '-p', f'report_dir:={out / "report"}',
                             '-p', f'bag_dir:={out / "bag"}'],
    }
    for node in NODES:
        graph.start_node(node, '--params-file', str(params / f'{node}.yaml'),
                         *args.get(node, []), *extra.get(node, []))
    return inboxes


def run(args, out: Path, say) -> dict:
    t_start = time.monotonic()
    last = STAGES.index(args.stop_after)
    summary: dict = {'configurations_requested': args.configurations,
                     'real_time_factor': args.real_time_factor, 'stages': {}}
    with Graph(out / 'logs') as graph:
        say(f'ROS_DOMAIN_ID {graph.domain_id}; real-time factor {args.real_time_factor:g}')
        clock = graph.probe.subscribe('/clock/status', DiagnosticStatus, latched=True)
        st = start_graph(graph, out, args.configurations, args.real_time_factor)
        for node, inbox in st.items():
            try:
                inbox.wait(timeout=60, what=f'status of {node}')
            except WaitTimeout as exc:
                raise ExperimentFailed(f'{node} did not start: {exc}') from None
        say(f'{len(st)} nodes up')
        wait_state(st['sem_camera_node'], lambda m: number(m, 'frames') >= 5, 120,
                   'five SEM frames', 0)
        summary.update(global_focus(graph, st, say))
        summary['stages']['focus'] = round(time.monotonic() - t_start, 1)
        if last >= 1:
            t_acquire = time.monotonic()
            summary.update(acquire(graph, st, say))
            summary['stages']['acquire'] = round(time.monotonic() - t_start, 1)
            summary['acquisition_wall_s'] = round(time.monotonic() - t_acquire, 1)
        if last >= 2:
            summary.update(solve(graph, st, say))
            summary['stages']['solve'] = round(time.monotonic() - t_start, 1)
        if last >= 3:
            summary.update(validate(graph, st, say))
            summary['stages']['validate'] = round(time.monotonic() - t_start, 1)
        if clock.last is not None:       # wall time the clock waited for the camera/tracker
            summary['clock_held_s'] = number(clock.last, 'held_s')
        results = graph.close()
    unclean = [n for n, r in results.items() if r.returncode != 0 or r.seconds > 2.0]
    say('stopped every process' + (f'; not cleanly: {", ".join(unclean)}' if unclean else ''))
    summary['wall_s'] = round(time.monotonic() - t_start, 1)
    summary['bag'] = str(out / 'bag')
    _print_summary(summary, say)
    if (out / 'bag' / 'metadata.yaml').is_file():
        say('report: reading the bag for its plots')
        try:
            summary['report'] = str(write_report(out, summary))
        except BagError as exc:
            raise ExperimentFailed(f'report: {exc}', summary) from None
        say(f'report: {summary["report"]}')
    if unclean:
        raise ExperimentFailed(f'not stopped cleanly within 2 s: {", ".join(unclean)}',
                               summary)
    return summary


def camera_settings(root: Path) -> dict:
    """The experiment's settings of the SEM camera (config/calibration_experiment)."""
    return yaml.safe_load((root / 'config' / 'calibration_experiment' /
                           'sem_camera_node.yaml').read_text())['/**']['ros__parameters']


def sphere_roi(width: int, height: int) -> list[int]:
    """The autofocus ROI on the sphere, [x, y, w, h] px: 36 px of 256 (10 µm) at the centre;
    the micro-beam beside it moves the depth fit's peak with the orientation (refits of the
    frames of one experiment's bag: 0.58 µm std over its 50 records at 36 px, 0.69 at 44,
    0.77 at 80)."""
    half = width * 18 // 256
    return [width // 2 - half, height // 2 - half, 2 * half, 2 * half]


def global_focus(graph, st, say) -> dict:
    say('global autofocus on the sphere')
    msg = autofocus_job(graph, st['autofocus_node'], 'global autofocus')
    if msg.message != 'converged':
        raise ExperimentFailed(f'global autofocus: {msg.message}')
    frames = int(number(msg, 'frames'))
    wd = number(msg, 'working_distance')
    say(f'in focus after {frames} frames at WD {wd * 1e3:.4f} mm')
    cam = camera_settings(graph.root)
    set_params(graph, '/autofocus_node', roi=sphere_roi(int(cam['width']), int(cam['height'])))
    return {'frames_to_focus': frames, 'focus_working_distance_m': wd}


def acquire(graph, st, say) -> dict:
    cal = st['calibration_node']
    n0 = len(cal)
    say(call(graph, '/calibration/acquire', retry_on='no joint_states'))
    shown = {'done': -1, 't': 0.0}

    def progress(m):
        v = values(m)
        done = int(float(v.get('configurations_done', 0)))
        if done != shown['done'] or time.monotonic() - shown['t'] > 15:
            shown.update(done=done, t=time.monotonic())
            depth = number(m, 'depth_error')
            say(f'acquisition: {done}/{v.get("configurations_total")} configurations, '
                f'{v.get("skipped", 0)} skipped; {v.get("phase", m.message)}; error '
                f'{number(m, "residual_px"):.2f} px, depth '
                + (f'{depth * 1e6:+.1f} µm' if math.isfinite(depth) else 'not measured'))

    started = wait_state(cal, lambda m: m.message.startswith('acquiring'), 60, 'acquisition '
                         'start', n0)
    msg = wait_state(cal, lambda m: not m.message.startswith('acquiring'), 3600,
                     'acquisition', cal.messages.index(started), progress)
    if not msg.message.startswith('acquired'):
        raise ExperimentFailed(f'acquisition: {msg.message}')
    say(msg.message)
    if values(msg).get('bag'):                  # the recorder closes its bag meanwhile
        bag = wait_state(cal, lambda m: values(m).get('bag') not in ('recording', 'closing'),
                         60, 'the acquisition\'s bag closed', cal.messages.index(msg))
        say(f'the acquisition\'s bag: {values(bag)["bag"]}')
    done = int(number(msg, 'configurations_done'))
    return {'configurations_recorded': done,
            'configurations_skipped': int(number(msg, 'skipped'))}


def solve(graph, st, say) -> dict:
    cal = st['calibration_node']
    n0 = len(cal)
    say(call(graph, '/calibration/solve'))
    msg = wait_state(cal, lambda m: m.message == 'solved' or m.message.startswith('failed'),
                     300, 'solve', n0)
    if msg.message != 'solved':
        raise ExperimentFailed(f'solve: {msg.message}')
    v = {k: number(msg, k) for k in ('configurations_done', 'rms_residual', 'holdout',
                                     'spread_nominal', 'spread', 'identifiable',
                                     'solve_seconds')}
    say(f'solved: {int(v["configurations_done"])} configurations used, '
        f'{int(v["identifiable"])} parameters identifiable, r.m.s. residual '
        f'{v["rms_residual"] * 1e6:.2f} µm, held-out {v["holdout"] * 1e6:.2f} µm')
    return {'configurations_used': int(v['configurations_done']),
            'rms_residual_m': v['rms_residual'], 'holdout_rms_m': v['holdout'],
            'identifiable_parameters': int(v['identifiable']),
            'solve_s': v['solve_seconds']}


def validate(graph, st, say) -> dict:
    cal = st['calibration_node']
    n0 = len(cal)
    say(call(graph, '/calibration/validate', retry_on='no joint_states'))
    started = wait_state(cal, lambda m: m.message.startswith('validating'), 60,
                         'validation start', n0)
    msg = wait_state(cal, lambda m: not m.message.startswith('validating'), 1800,
                     'validation', cal.messages.index(started))
    if not msg.message.startswith('validated'):
        raise ExperimentFailed(f'validation: {msg.message}')
    say(msg.message)
    return {'open_loop_max_error_nominal_m': number(msg, 'open_loop_error_nominal'),
            'open_loop_max_error_calibrated_m': number(msg, 'open_loop_error_calibrated')}


def _print_summary(s: dict, say) -> None:
    def um(key):
        v = s.get(key)
        return '–' if v is None or (isinstance(v, float) and math.isnan(v)) else \
            f'{v * 1e6:.2f} µm'
    say('summary: frames to focus {}, configurations used {} of {}, r.m.s. residual {}, '
        'open-loop max error nominal {} → calibrated {}; {:.0f} s wall ({:.0f} s of it with '
        'the clock held for the camera, tracker or robot)'.format(
            s.get('frames_to_focus', '–'), s.get('configurations_used', '–'),
            s.get('configurations_requested'), um('rms_residual_m'),
            um('open_loop_max_error_nominal_m'), um('open_loop_max_error_calibrated_m'),
            s.get('wall_s', 0.0), s.get('clock_held_s', 0.0)))


def write_report(out: Path, s: dict) -> Path:
    """``report/experiment.md``: the summary's figures, the run's plots from the bag (focus,
    servo error, sample frames), then the solver's and the validation's own reports."""
    rep = report_dir(out)

    def um(key):
        v = s.get(key)
        return '–' if v is None or (isinstance(v, float) and math.isnan(v)) else \
            f'{v * 1e6:.2f} µm'
    def sec(key, digits=0):
        v = s.get(key)
        return '–' if v is None or (isinstance(v, float) and math.isnan(v)) else \
            f'{v:.{digits}f} s'
    rows = [('frames to focus (global autofocus)', s.get('frames_to_focus', '–'), ''),
            ('configurations used / requested',
             f'{s.get("configurations_used", "–")} / {s.get("configurations_requested")}', ''),
            ('configurations skipped', s.get('configurations_skipped', '–'), ''),
            ('r.m.s. residual', um('rms_residual_m'), ''),
            ('held-out r.m.s. prediction error', um('holdout_rms_m'), 'reported'),
            ('open-loop max error, nominal model (truth)', um('open_loop_max_error_nominal_m'),
             'hundreds of µm (paper)'),
            ('open-loop max error, calibrated model (truth)',
             um('open_loop_max_error_calibrated_m'), '≤ 1 µm (paper: < 10 µm)'),
            ('acquisition wall time', sec('acquisition_wall_s'),
             '≤ 300 s at real-time factor 10 for 50 configurations'),
            ('solve time', sec('solve_s', 3), '≤ 0.5 s for 50 configurations'),
            ('real-time factor', s.get('real_time_factor'), ''),
            ('wall time', f'{s.get("wall_s", 0.0):.0f} s', '≤ 600 s with the set-up'),
            ('of it, the clock held for the camera, tracker or robot',
             f'{s.get("clock_held_s", 0.0):.0f} s', '')]
    lines = ['| figure | value | target |', '|---|---|---|']
    lines += [f'| {k} | {v} | {t} |' for k, v, t in rows]
    lines.append('')
    lines += run_plot_sections(out / 'bag', rep)
    if (rep / 'report.md').is_file():
        lines += ['## Calibration', '', 'Parameter table, identifiability and residuals: '
                  '[report.md](report.md).', '']
        if (rep / 'residuals.png').is_file():
            lines += ['![Residual per configuration](residuals.png)', '']
    if (rep / 'validation.md').is_file():
        lines += ['## Open-loop validation', '', 'Figures: [validation.md](validation.md); '
                  'samples: open_loop_drift.csv.', '']
        if (rep / 'open_loop_drift.png').is_file():
            lines += ['![Open-loop drift, nominal vs calibrated](open_loop_drift.png)', '']
    return write_experiment_report(out, 'Point-link calibration experiment', lines)
