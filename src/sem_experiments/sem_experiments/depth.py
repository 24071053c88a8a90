"""The ``depth`` experiment: depth control of the cantilever from focus alone, over ROS.

The autofocus paper's execution phase (Sec. III-B.2, Fig. 7): a tip-less cantilever held by
the robot above a 500 × 10 × 20 µm³ silicon micro-part (scene ``cantilever``, ×8300, 512² at
180 ns: DOF ≈ 26 µm, the paper's 27.3 µm). Starts ``sem_clock``, ``robot_driver_node``,
``sem_camera_node``, ``autofocus_node`` and ``depth_control`` on simulated time, and the
recorder. First, with
the cantilever moved out of the field and the lens where the operator left it on the stage,
the part's depth: autofocus in an ROI on the part and its edge, then focus tracking on its
top face, still (the median of 8 tracking fits). Then each of ``--runs`` runs starts the
cantilever at another height above the part (``--heights``):

1. global autofocus on the whole frame (the initialization phase);
2. autofocus in the cantilever's ROI, then focus tracking there;
3. the ``depth_control`` node (``autofocus_node.depth_control.DepthControl``, in ROS time)
   lowers the cantilever along the beam on ``/autofocus/depth_fit``: at most
   ``--max-speed``, slowing in proportion to what is left to the near edge of the part's
   depth of field; stopped DOF/2 short of it (a moving estimate lags), measured still, then
   lowered at a fifth of the speed until the still estimate is within 1 µm of it. The
   experiment sets its ``reference_depth`` (the part's depth) and ``dof``, calls
   ``/depth_control/approach`` and waits for ``/depth_control/status`` to end.

The ROIs are where an operator would draw them on this layout (the paper finds them by
template matching). Only the SEM contract and the robot's joints are used to control;
``/sim/sem_truth`` (the TCP's true depth: the cantilever's top face is half its thickness
above it) is read for the figures only. ``summary.json``: the part's measured depth and its
error; per run the passes and the cantilever's final true depth; the standard deviation of
the final depths (the paper: 1.18 µm over 5 runs) and their distance to the target edge.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState, Range
from std_srvs.srv import SetBool

from autofocus_node.depth_control import still_estimate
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
    Progress,
    autofocus_job,
    call,
    job_number,
    number,
    ramp_joints,
    set_params,
    start_recorder,
    stop_recorder,
    values,
    wait_state,
)
from sem_ros.graph import Graph, WaitTimeout

SIZE, DWELL, MAG = 512, 180e-9, 8300.0
PART_ROI = [40, 360, 420, 90]        # the micro-part's top face, below the cantilever …
PART_ROI_WIDE = [16, 340, 480, 160]  # … and with its far edge (its only sharp feature)
CANT_ROI = [40, 40, 250, 180]        # the cantilever's shank
START_XY = (6e-6, -8e-6)             # x, y stages: the cantilever beside the part in the image
SIM = ('-p', 'use_sim_time:=true')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--runs', type=int, default=5)
    parser.add_argument('--heights', nargs='+', type=float,
                        default=[60e-6, 85e-6, 110e-6, 135e-6, 160e-6],
                        help='start heights of the cantilever above the part [m], per run '
                             '(cycled)')
    parser.add_argument('--max-speed', type=float, default=5e-6, help='[m/s]')
    parser.add_argument('--gain', type=float, default=0.5, help='approach gain [1/s]')
    parser.add_argument('--real-time-factor', type=float, default=1.0)


def part_top(graph: Graph) -> tuple[float, float]:
    """The micro-part's true top face [m] and the cantilever's half thickness [m], from the
    scene file (for the figures, never for control)."""
    from sem_camera_node.scene import load_scene

    scene = load_scene(graph.root / 'config' / 'scenes' / 'cantilever.yaml')
    obj = {o.name: o for o in scene.objects}
    part, cant = obj['micro_part'], obj['cantilever']
    return float(part.pose.p[2] - part.size[2] / 2), float(cant.size[0] / 2)


def run(args, out: Path, say) -> dict:
    if args.runs < 1 or not args.heights or min(args.heights) <= 0:
        raise ExperimentFailed('--runs must be ≥ 1 and every --heights value > 0')
    t_start = time.monotonic()
    runs = []
    with Graph(out / 'logs') as graph:
        truth = graph.probe.subscribe('/sim/sem_truth', JointState)
        state = graph.probe.subscribe('/sem/state', JointState)
        joints = graph.probe.subscribe('/joint_states', JointState)
        af = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
        fit = graph.probe.subscribe('/autofocus/depth_fit', Range)
        graph.start_node('sem_clock', '-p', f'real_time_factor:={args.real_time_factor}')
        graph.start_node('robot_driver_node', *SIM, '-p', 'command_timeout:=1.0')
        graph.start_node('sem_camera_node', *SIM, '-p', 'scene:=cantilever',
                         '-p', f'magnification:={MAG}', '-p', f'width:={SIZE}',
                         '-p', f'height:={SIZE}', '-p', f'dwell_time:={DWELL}')
        graph.start_node('autofocus_node', *SIM, '-p', 'method:=model')
        dc = graph.probe.subscribe('/depth_control/status', DiagnosticStatus, latched=True)
        graph.start_node('depth_control', *SIM, '-p', f'gain:={args.gain}',
                         '-p', f'max_speed:={args.max_speed}')
        try:
            truth.wait_count(3, timeout=90)
            joints.wait(timeout=30, what='joint states')
            af.wait(timeout=30, what='autofocus status')
            dc.wait(timeout=30, what='depth control status')
        except WaitTimeout as exc:
            raise ExperimentFailed(f'the graph did not start: {exc}') from None
        top, half_thickness = part_top(graph)
        s = state.last
        dof = depth_of_field_of_pixel(named(s, 'pixel_size'), top, named(s, 'aperture'))
        say(f'cantilever scene at ×{MAG:g}, {SIZE}² at {DWELL * 1e9:.0f} ns: DOF '
            f'{dof * 1e6:.1f} µm; the part\'s top face at {top * 1e3:.4f} mm (truth)')
        rec = start_recorder(graph, out / 'bag', [
            '/sem/image', '/sem/state', '/sim/sem_truth', '/joint_states', '/autofocus/status',
            '/autofocus/depth', '/autofocus/depth_fit', '/velocity_controller/commands',
            '/depth_control/status'])
        heights = [args.heights[k % len(args.heights)] for k in range(args.runs)]
        # the cantilever out of the field (y: its 20 µm width beyond the 35 µm field's edge)
        ramp_joints(graph, joints, [START_XY[0], -45e-6, -max(heights), 0.0, 0.0, 0.0],
                    timeout=120)
        part = measure_part(graph, af, fit, top, say)
        for k, h in enumerate(heights):
            runs.append(one_run(graph, k, h, dof, top, half_thickness, part['part_depth_m'],
                                args, truth, joints, af, dc, say))
        stop_recorder(rec, 'depth')
    finals = np.array([r['final_top_m'] for r in runs])
    gaps = np.array([r['final_gap_m'] for r in runs])
    summary = {
        'dof_m': dof, 'part_top_true_m': top, **part, 'runs': runs,
        'final_depth_std_m': float(np.std(finals)),
        'final_gap_mean_m': float(np.mean(gaps)),
        'target_gap_m': dof / 2,
        'frames_mean': float(np.mean([r['frames'] for r in runs])),
        'wall_s': round(time.monotonic() - t_start, 1), 'bag': str(out / 'bag')}
    try:
        summary['report'] = str(write_report(out, summary))
    except BagError as exc:
        raise ExperimentFailed(f'report: {exc}') from None
    say(f'final depth of the cantilever: std {summary["final_depth_std_m"] * 1e6:.2f} µm over '
        f'{len(runs)} runs (paper 1.18 µm); {summary["final_gap_mean_m"] * 1e6:.1f} µm above '
        f'the part on average (target DOF/2 = {dof / 2 * 1e6:.1f} µm); '
        f'{summary["frames_mean"]:.0f} frames per run')
    return summary


def focus(graph: Graph, af, roi, what: str) -> DiagnosticStatus:
    set_params(graph, '/autofocus_node', roi=roi)
    msg = autofocus_job(graph, af, what)
    if msg.message != 'converged':
        raise ExperimentFailed(f'{what}: {msg.message}')
    return msg


def track(graph: Graph, on: bool) -> None:
    res = graph.probe.call('/autofocus/track', SetBool, SetBool.Request(data=on), timeout=30)
    if not res.success:
        raise ExperimentFailed(f'autofocus tracking {"on" if on else "off"}: {res.message}')


def measure_part(graph, af, fit, top: float, say) -> dict:
    """The part's depth, once, before the runs (the paper: "the micropart depth has been
    measured initially by autofocusing in its ROI"), with the lens where the operator left it
    on the stage (the camera's start WD) and the cantilever moved out of the field (with it
    160 µm above and in the field, the model law once converged on the cantilever).

    Its top face holds little texture at 180 ns, so the autofocus ROI holds its far edge too
    (in the face alone the model law failed 1 of 3 ROS-free runs; the search failed or went mm
    away in 3 of 3), and tracking (Brenner, a high-pass measure that peaks on the face within
    a DOF) then refines it on the face alone. Started from the cantilever's focus instead,
    2-6 DOF above, the model law converged on false peaks 54-1200 µm away in 4 of 15 runs
    over ROS: far from focus the blur of the bright cantilever spreads into the part's ROI
    and raises its normalized variance above the part's own peak (0.66-0.74 at 10.0-11.2 mm
    against 0.64 in focus)."""
    p = focus(graph, af, PART_ROI_WIDE, 'autofocus on the part')
    set_params(graph, '/autofocus_node', roi=PART_ROI)
    track(graph, True)
    depth = still_depth(fit, 'the part')
    track(graph, False)
    say(f'the part in focus at {number(p, "working_distance") * 1e3:.4f} mm in '
        f'{int(number(p, "frames"))} frames, tracked still at {depth * 1e3:.4f} mm '
        f'({(depth - top) * 1e6:+.1f} µm from truth)')
    return {'part_depth_m': depth, 'part_depth_error_m': depth - top,
            'part_focus_frames': int(number(p, 'frames'))}


def one_run(graph, k, height, dof, top, half_thickness, part_depth, args, truth, joints, af,
            dc, say) -> dict:
    label = f'run {k + 1}'
    n_frames = len(truth)
    ramp_joints(graph, joints, [*START_XY, -height, 0.0, 0.0, 0.0], timeout=120)
    # the stages are there; the truth of a frame scanned after that (a few frames: a frame
    # in flight was rendered with the pose of its scan)
    n0 = len(truth)
    truth.wait(lambda m: len(truth) >= n0 + 4 and abs(
        named(m, 'object_depth') - named(truth.messages[-2], 'object_depth')) < 1e-7,
        since=n0, timeout=60, what='the cantilever still in the frames')
    start_top = named(truth.last, 'object_depth') - half_thickness
    say(f'{label}: the cantilever\'s top {(top - start_top) * 1e6:.1f} µm above the part')
    g = focus(graph, af, [0, 0, 0, 0], f'{label}: global autofocus')
    say(f'{label}: global focus at {number(g, "working_distance") * 1e3:.4f} mm in '
        f'{int(number(g, "frames"))} frames')
    c = focus(graph, af, CANT_ROI, f'{label}: autofocus on the cantilever')
    say(f'{label}: the cantilever in focus at {number(c, "working_distance") * 1e3:.4f} mm in '
        f'{int(number(c, "frames"))} frames')
    expected = height / args.max_speed / args.real_time_factor
    t0 = time.monotonic()
    track(graph, True)
    set_params(graph, '/depth_control', reference_depth=part_depth, dof=dof)
    before, n0 = job_number(dc.last), len(dc)
    say(f'{label}: {call(graph, "/depth_control/approach")}')
    end = wait_state(dc, lambda m: job_number(m) > before and
                     (m.message.startswith('done') or m.message.startswith('failed')),
                     120.0 + 4 * expected, f'{label}: the approach', n0,
                     Progress(say, f'{label}: the approach', every=5.0, text=lambda m: (
                         f'{m.message}, {(number(m, "estimate") - number(m, "target")) * 1e6:+.1f}'
                         f' µm to the target, {int(number(m, "passes"))} passes done')))
    track(graph, False)
    if not end.message.startswith('done'):
        raise ExperimentFailed(f'{label}: depth control {end.message}')
    est = number(end, 'estimate')
    passes = [{'still_estimate_m': float(e)}
              for e in values(end).get('pass_estimates', '').split(',') if e]
    for n, e in enumerate(passes):
        say(f'{label}, pass {n + 1}: {e["still_estimate_m"] * 1e3:.4f} mm still')
    truth.wait_count(len(truth) + 2, timeout=60)
    final_top = named(truth.last, 'object_depth') - half_thickness
    r = {'run': k + 1, 'start_height_m': top - start_top, 'stop_estimate_m': est,
         'target_m': part_depth - dof / 2, 'passes': passes, 'final_top_m': final_top,
         'final_gap_m': top - final_top,
         'approach_s': round(time.monotonic() - t0, 1), 'frames': len(truth) - n_frames}
    say(f'{label}: stopped at estimate {est * 1e3:.4f} mm (target '
        f'{(part_depth - dof / 2) * 1e3:.4f}) after {len(passes)} passes; the cantilever\'s '
        f'top at {final_top * 1e3:.4f} mm, '
        f'{r["final_gap_m"] * 1e6:.1f} µm above the part; {r["frames"]} frames')
    return r


def still_depth(fit, what: str, samples: int = 8) -> float:
    """Tracking on a still object: its depth [m] from the next 2 × ``samples`` depth fits
    (``still_estimate``, as the depth_control node takes it)."""
    n0 = len(fit)
    try:
        fit.wait_count(n0 + 2 * samples, timeout=120)
    except WaitTimeout as exc:
        raise ExperimentFailed(f'{what}: no depth from tracking: {exc}') from None
    return still_estimate([m.range for m in fit.messages[n0:]], samples)


def write_report(out: Path, s: dict) -> Path:
    rep = report_dir(out)
    lines = [f'Cantilever above the micro-part at ×{MAG:g}, {SIZE}² at {DWELL * 1e9:.0f} ns; '
             f'DOF {s["dof_m"] * 1e6:.1f} µm; the part\'s true top face at '
             f'{s["part_top_true_m"] * 1e3:.4f} mm. Target: the near edge of the part\'s depth '
             f'of field, {s["target_gap_m"] * 1e6:.1f} µm above it.', '',
             f'The part\'s depth, measured once before the runs: {s["part_depth_m"] * 1e3:.4f} mm '
             f'({s["part_depth_error_m"] * 1e6:+.1f} µm from truth).', '',
             '| run | start above part µm | passes | stop estimate mm | '
             'final top mm | final gap µm | frames |', '|---|---|---|---|---|---|---|']
    for r in s['runs']:
        lines.append(f'| {r["run"]} | {r["start_height_m"] * 1e6:.1f} | '
                     f'{len(r["passes"])} | {r["stop_estimate_m"] * 1e3:.4f} | '
                     f'{r["final_top_m"] * 1e3:.4f} | {r["final_gap_m"] * 1e6:.1f} | '
                     f'{r["frames"]} |')
    lines += ['', f'Standard deviation of the final depth: {s["final_depth_std_m"] * 1e6:.2f} µm '
              f'over {len(s["runs"])} runs (paper: 1.18 µm over 5).', '']
    lines += run_plot_sections(out / 'bag', rep)
    return write_experiment_report(out, 'Depth control experiment', lines)
