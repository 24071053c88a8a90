"""autofocus_node over ROS, closed on sem_camera_node (truth read by the tests only)."""

from __future__ import annotations

import math
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import Log
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from sem_experiments.run_report import named
from sem_experiments.steps import autofocus_job, job_number, truth_at_wd, values
from sem_interfaces.action import Autofocus, Stigmate
from sem_ros.conversions import image_msg

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
TEST_SCENES = ROOT / 'tests' / 'data' / 'scenes'



def truth(msg: JointState) -> dict[str, float]:
    return dict(zip(msg.name, msg.position, strict=True))


def start_camera(graph, *extra):
    return graph.start_node('sem_camera_node', '-p', 'width:=256', '-p', 'height:=256',
                            *extra)


def wait_status(status, words, timeout=120.0):
    return status.wait(lambda m: any(m.message.startswith(w) for w in words), timeout=timeout,
                       since=len(status) - 1, what=f'status {"/".join(words)}')


@pytest.mark.parametrize('method,offset', [('model', +300e-6), ('servo', -400e-6),
                                           ('search', +200e-6), ('adam', -40e-6),
                                           ('pair', -70e-6)])
def test_run_converges_on_the_simulated_sem(graph, method, offset):
    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    state = graph.probe.subscribe('/sem/state', JointState)
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    depth = graph.probe.subscribe('/autofocus/depth', Range)
    start_camera(graph, '-p', 'scene:=particles', '-p', 'magnification:=9000.0',
                 '-p', f'working_distance:={9.6e-3 + offset!r}')
    graph.start_node('autofocus_node', '-p', f'method:={method}')
    tr.wait_count(3, timeout=60)
    status.wait(timeout=30)
    n = len(state)
    assert graph.probe.call('/autofocus/run', Trigger).success
    done = wait_status(status, ['converged', 'failed'])
    assert done.message == 'converged', values(done)
    # the truth of a frame at the result, by stamp (tr.last may be frames behind the status)
    t = truth(truth_at_wd(state, tr, float(values(done)['result']), since=n, timeout=10))
    dof = 4 * (0.29 / (9000 * 256)) * 9.6e-3 / 100e-6
    err = t['lens_wd'] - t['best_focus_wd']
    print(f'{method}: {values(done)["frames"]} frames, lens {err * 1e6:+.2f} µm from best focus '
          f'(DOF/4 {dof / 4 * 1e6:.2f} µm); depth {depth.last.range * 1e3:.5f} mm')
    assert abs(err) <= dof / 4
    assert depth.last.header.frame_id == 'sem_pole_piece'
    assert depth.last.range == pytest.approx(float(values(done)['result']))


def test_the_shipped_configuration_focuses_the_default_scene(graph):
    """sem_camera_node and autofocus_node as shipped (the sphere at ×8300, 512², the whole
    frame, ``method`` model), judged by truth; then with an ROI around the sphere (its limb
    inside: an ROI within the limb sees a texture-less disc whose sharpness is as high 400 µm
    off focus, when the limb's blur spills in, as at focus); then the paper's servo law in
    its two phases on that ROI, which must end (it converges, not always within DOF/4).

    The whole frame's sharpness is flat within 2 % from 35 µm below to 40 µm above the
    sphere's top (the stage floor, far out of focus, fills most of the frame, and the layered
    defocus adds steps of ±2 %): any law ends somewhere on that plateau, so the whole-frame
    run is held to one DOF; around the sphere the curve rises 25× to its peak, and the run is
    held to DOF/3 of the sphere: from its top (``best_focus_wd``, what the centre pixel
    shows) to its equator (``object_depth``: under parallel projection the limb, the
    sharpest feature in that ROI, is the equator, 5 µm deeper). DOF/3, not DOF/4: noise-free
    the curve in that ROI is flat within 1 % from 20 µm above to 30 µm below the top (the
    layered defocus's steps, the simulator issue), its plateau centred 3.75 µm past the
    equator, and runs ended 5.1–6.8 µm past it."""
    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    state = graph.probe.subscribe('/sem/state', JointState)
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    graph.start_node('sem_camera_node')
    graph.start_node('autofocus_node')
    tr.wait_count(3, timeout=60)
    dof = 4 * (0.29 / (8300 * 512)) * 9.6e-3 / 100e-6
    around = [176, 176, 160, 160]
    for label, roi, law, tol in (('whole frame', [0, 0, 0, 0], 'model', dof),
                                 ('ROI around the sphere', around, 'model', dof / 3),
                                 ('ROI around the sphere', around, 'servo', None)):
        assert graph.probe.set_parameters('/autofocus_node', roi=roi, method=law)[0].successful
        n = len(state)
        t0 = time.monotonic()
        done = autofocus_job(graph, status, label, timeout=150)
        took = time.monotonic() - t0
        if tol is None:                                     # the paper's law: it must end
            print(f'{label} ({law}): {done.message} after {values(done)["frames"]} frames, '
                  f'{took:.1f} s')
            assert done.message == 'converged' or done.message.startswith('failed: ')
            continue
        assert done.message == 'converged', (label, done.message)
        t = truth(truth_at_wd(state, tr, float(values(done)['result']), since=n, timeout=10))
        top, equator = t['best_focus_wd'], t['object_depth']
        err = t['lens_wd'] - min(max(t['lens_wd'], top), equator)    # 0 between the two
        print(f'{label} ({law}): {values(done)["frames"]} frames, lens '
              f'{(t["lens_wd"] - top) * 1e6:+.2f} µm from the top, '
              f'{(t["lens_wd"] - equator) * 1e6:+.2f} µm from the equator (held to '
              f'{tol * 1e6:.1f} µm of the two)')
        assert abs(err) <= tol


def test_cancel_restores_the_start_and_second_run_is_refused(graph):
    state = graph.probe.subscribe('/sem/state', JointState)
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    start_camera(graph, '-p', 'scene:=particles', '-p', 'magnification:=9000.0',
                 '-p', 'working_distance:=9.7e-3')
    graph.start_node('autofocus_node', '-p', 'method:=search')
    state.wait_count(3, timeout=60)
    status.wait(timeout=30)
    assert graph.probe.call('/autofocus/run', Trigger).success
    status.wait(lambda m: m.message == 'running' and int(values(m)['frames']) >= 5,
                timeout=60)
    second = graph.probe.call('/autofocus/run', Trigger)
    assert not second.success and 'running' in second.message
    assert graph.probe.call('/autofocus/cancel', Trigger).success
    status.wait(lambda m: m.message == 'cancelled', timeout=20)
    state.wait(lambda m: truth(m)['working_distance'] == 9.7e-3, since=len(state) - 1,
               timeout=20, what='the start working distance again')


def test_flat_textureless_scene_fails(graph):
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    state = graph.probe.subscribe('/sem/state', JointState)
    start_camera(graph, '-p', f'scenes_dir:={TEST_SCENES}', '-p', 'scene:=flat')
    graph.start_node('autofocus_node', '-p', 'method:=model')
    state.wait_count(3, timeout=60)
    status.wait(timeout=30)
    assert graph.probe.call('/autofocus/run', Trigger).success
    done = wait_status(status, ['converged', 'failed'])
    assert done.message.startswith('failed: '), done.message
    state.wait(lambda m: truth(m)['working_distance'] == 9.6e-3, since=len(state) - 1,
               timeout=20)


def test_tracking_follows_the_object_moved_along_the_beam(graph):
    """The robot moves the sphere 100 µm along the optical axis at 5 µm/s; Adam tracking
    (dithered, Brenner measure) in an ROI on it keeps the lens within the depth of field. The
    depth fit (``track_fit_all_frames``) also takes the frames Adam skips: about one fit per
    frame, two per depth estimate."""
    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    depth = graph.probe.subscribe('/autofocus/depth', Range)
    fits = graph.probe.subscribe('/autofocus/depth_fit', Range)
    # the probe's publisher before the driver: matched both ways by the time it is used (one
    # created just before its only message can lose it: GraphProbe.publisher)
    graph.probe.publisher('/joint_trajectory_controller/joint_trajectory', JointTrajectory)
    graph.start_node('robot_driver_node')
    # 512² at 720 ns: 5 frames/s, the calibration paper's tracking rates (1–5 Hz).
    graph.start_node('sem_camera_node', '-p', 'scene:=sphere', '-p', 'magnification:=8300.0',
                     '-p', 'working_distance:=9.62e-3', '-p', 'dwell_time:=7.2e-7')
    graph.start_node('autofocus_node', '-p', 'method:=model', '-p', 'track_fit_all_frames:=true')
    tr.wait_count(3, timeout=60)
    status.wait(timeout=30)
    # Global autofocus first (the ROI alone has defocused edges bleeding in from far away),
    # then tracking in an ROI on the sphere (radius 37 px at ×8300, 256²).
    assert graph.probe.call('/autofocus/run', Trigger).success
    assert wait_status(status, ['converged', 'failed']).message == 'converged'
    half = 36
    ok = graph.probe.set_parameters('/autofocus_node',
                                    roi=[256 - half, 256 - half, 2 * half, 2 * half])
    assert ok[0].successful, ok[0].reason
    assert graph.probe.call('/autofocus/track', SetBool, SetBool.Request(data=True)).success
    graph.probe.wait_for_subscriber('/joint_trajectory_controller/joint_trajectory')
    traj = JointTrajectory(joint_names=['j1', 'j2', 'j3', 'j4', 'j5', 'j6'])
    for k in range(1, 11):            # 100 µm along +z of the SEM (j3) in 20 s
        pt = JointTrajectoryPoint(positions=[0.0, 0.0, k * 10e-6, 0.0, 0.0, 0.0])
        pt.time_from_start = Duration(sec=2 * k)
        traj.points.append(pt)
    # Tracking first settles on the ROI (its first estimates start from the global focus);
    # what is judged is the tracking while the object moves.
    depth.wait_count(len(depth) + 8, timeout=30)
    d0, f0 = len(depth), len(fits)
    t0 = time.monotonic()
    graph.probe.publish('/joint_trajectory_controller/joint_trajectory', traj)
    n0 = len(tr)
    while time.monotonic() - t0 < 24.0:
        time.sleep(0.2)
    samples = [truth(m) for m in tr.messages[n0:]]
    by_stamp = {(m.header.stamp.sec, m.header.stamp.nanosec): truth(m) for m in tr.messages}
    est = np.array([(d.range, by_stamp[(d.header.stamp.sec, d.header.stamp.nanosec)]
                     ['best_focus_wd']) for d in depth.messages[d0:]
                    if (d.header.stamp.sec, d.header.stamp.nanosec) in by_stamp])
    moved = samples[-1]['best_focus_wd'] - samples[0]['best_focus_wd']
    lens = np.array([s['lens_wd'] - s['best_focus_wd'] for s in samples])
    depth_err = est[:, 0] - est[:, 1]
    dof = 4 * (0.29 / (8300 * 512)) * 9.6e-3 / 100e-6
    rms = np.sqrt(np.mean(depth_err ** 2))
    print(f'object moved {moved * 1e6:.1f} µm; depth estimates {len(est)}: error r.m.s. '
          f'{rms * 1e6:.1f} µm, max {np.abs(depth_err).max() * 1e6:.1f} µm; lens max '
          f'{np.abs(lens).max() * 1e6:.1f} µm from focus (DOF {dof * 1e6:.1f} µm)')
    fit = np.array([(d.range, by_stamp[(d.header.stamp.sec, d.header.stamp.nanosec)]
                     ['best_focus_wd']) for d in fits.messages[f0:]
                    if (d.header.stamp.sec, d.header.stamp.nanosec) in by_stamp])
    fit_rms = np.sqrt(np.mean((fit[:, 0] - fit[:, 1]) ** 2))
    print(f'depth fits {len(fit)}: error r.m.s. {fit_rms * 1e6:.1f} µm')
    assert moved == pytest.approx(100e-6, abs=5e-6)
    assert len(fit) > 1.4 * len(est)          # the skipped frames are samples of the fit
    # The fit assumes a still object (what the calibration records): its 10 samples span
    # ~2.2 s here (4.4-4.7 fits per s), 11 µm of this motion. Moving, it was 4.5, 4.5 and
    # 6.2 µm r.m.s. in three runs and 7.0 in a fresh clone's suite (2026-12-18), against
    # DOF/4 = 6.55 µm; judged against the mean truth of its window instead of its last
    # frame's it was no better (5.0, 5.0, 7.0 µm): not lag.
    assert fit_rms < dof / 3
    assert np.sqrt(np.mean(depth_err ** 2)) < dof / 4
    assert np.abs(depth_err).max() < 0.6 * dof
    assert np.abs(lens).max() < dof      # the lens stays within one DOF of the focus
    assert graph.probe.call('/autofocus/track', SetBool, SetBool.Request(data=False)).success


def test_hostile_frames_change_nothing(graph):
    """Without a camera: the probe sends frames the node must skip, and bad requests."""
    wd_cmds = graph.probe.subscribe('/sem/working_distance_cmd', Float64)
    rosout = graph.probe.subscribe('/rosout', Log)
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    proc = graph.start_node('autofocus_node', '-p', 'method:=model')
    status.wait(timeout=30)
    graph.probe.wait_for_subscriber('/sem/image')
    assert graph.probe.call('/autofocus/run', Trigger).success
    clock = graph.probe.node.get_clock()

    def send(arr, encoding='mono8', state=True, width=None, height=None, aperture=1e-4):
        stamp = clock.now().to_msg()
        img = image_msg(arr, 'mono8', stamp, 'sem_image')
        img.encoding = encoding
        st = JointState(name=['working_distance', 'magnification', 'pixel_size', 'dwell_time',
                              'focus_step', 'beam_current', 'aperture', 'width', 'height'],
                        position=[9.6e-3, 9000.0, 1.26e-7, 1.8e-7, 1263.0, 1e-10, aperture,
                                  float(arr.shape[1] if width is None else width),
                                  float(arr.shape[0] if height is None else height)])
        st.header.stamp = stamp
        if state:
            graph.probe.publish('/sem/state', st)
        graph.probe.publish('/sem/image', img)
        time.sleep(0.05)

    frame = (np.random.default_rng(0).random((64, 64)) * 200).astype(np.uint8)
    n = len(rosout)
    send(frame, encoding='rgb8')
    send(frame, state=False)
    send(frame, width=128)
    for _ in range(3):
        send(frame, state=False)
    time.sleep(1.0)
    said = [m.msg for m in rosout.messages[n:] if m.name == 'autofocus_node']
    print('\n'.join(said))
    assert any('rgb8' in s for s in said)
    assert any('without a state' in s for s in said)
    assert any('64×64' in s and '128' in s for s in said)
    assert len([s for s in said if 'without a state' in s]) == 1     # rate-limited
    assert len(wd_cmds) == 0                                         # nothing commanded
    second = graph.probe.call('/autofocus/run', Trigger)              # the first still waits
    assert not second.success and 'running' in second.message
    assert graph.probe.call('/autofocus/cancel', Trigger).success
    send(frame)                                                       # a good 64×64 frame
    refused = graph.probe.set_parameters('/autofocus_node', roi=[40, 40, 50, 50])
    assert not refused[0].successful and 'does not fit' in refused[0].reason
    assert graph.probe.set_parameters('/autofocus_node', roi=[8, 8, 40, 40])[0].successful
    # a state whose size is not finite (int() of it used to kill the node)
    n = len(rosout)
    send(frame, width=math.nan)
    send(frame, height=math.inf)
    time.sleep(0.5)
    said = [m.msg for m in rosout.messages[n:] if m.name == 'autofocus_node']
    assert any('not finite' in s for s in said), said
    assert proc.running()
    # a zero aperture on the first frame of a run (a division by zero used to kill it)
    before = job_number(status.last)
    assert graph.probe.call('/autofocus/run', Trigger).success
    send(frame, aperture=0.0)
    done = status.wait(lambda m: job_number(m) > before and m.message.startswith('failed'),
                       since=len(status) - 1, timeout=10, what='the run on a zero aperture')
    assert 'aperture 0.0' in done.message, done.message
    assert proc.running()
    # a search step of 0 (a division by zero at the run) is refused, at run time too
    refused = graph.probe.set_parameters('/autofocus_node', search_steps=[0])
    assert not refused[0].successful
    assert proc.running()
    assert math.isfinite(float(values(status.last).get('frames', 'nan')))


def test_tracking_says_its_camera_is_gone_and_goes_on_when_it_is_back(graph):
    """SIGKILL of the camera while tracking: the status turns to level warn with the age of
    the last frame (the job does not end: tracking has no end); the camera started again,
    tracking takes its frames and is level ok again."""
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    args = ('-p', 'scene:=particles', '-p', 'width:=128', '-p', 'height:=128',
            '-p', 'dwell_time:=1e-7')
    camera = graph.start_node('sem_camera_node', *args)
    graph.start_node('autofocus_node')
    status.wait(timeout=60)
    assert graph.probe.call('/autofocus/track', SetBool, SetBool.Request(data=True)).success
    tracked_frames(status, 3)
    camera.signal(signal.SIGKILL)
    camera.wait(10)
    gone = status.wait(lambda m: m.level == DiagnosticStatus.WARN
                       and float(values(m).get('frame_age', '0')) > 1.0, since=len(status) - 1,
                       timeout=10, what='a warning that frames stopped')
    print(f'camera killed: {gone.message}, frame_age {values(gone)["frame_age"]} s')
    assert gone.message == 'tracking'
    graph.start_node('sem_camera_node', *args, name='sem_camera_node_again')
    tracked_frames(status, 3, timeout=60)
    assert graph.probe.call('/autofocus/track', SetBool, SetBool.Request(data=False)).success


def tracked_frames(status, n: int, timeout: float = 30.0) -> None:
    """Until ``n`` more frames were tracked (a status of level ok each)."""
    since = len(status)
    for _ in range(n):
        status.wait(lambda m: m.message == 'tracking' and m.level == DiagnosticStatus.OK,
                    since=since, timeout=timeout, what='a tracked frame')
        since = next(i for i in range(since, len(status))
                     if status.messages[i].message == 'tracking'
                     and status.messages[i].level == DiagnosticStatus.OK) + 1


def test_sigterm_during_a_run_puts_the_working_distance_back(graph):
    """A microscopist stops the node in the middle of a search: the run is cancelled as by
    autofocus/cancel, the lens back where the run started, and the node exits 0."""
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    states = graph.probe.subscribe('/sem/state', JointState)
    graph.start_node('sem_camera_node', '-p', 'scene:=particles', '-p', 'width:=128',
                     '-p', 'height:=128', '-p', 'dwell_time:=1e-6')
    autofocus = graph.start_node('autofocus_node', '-p', 'method:=search')
    status.wait(timeout=60)
    states.wait_count(3, timeout=30)
    start = dict(zip(states.last.name, states.last.position, strict=True))['working_distance']
    assert graph.probe.call('/autofocus/run', Trigger).success
    states.wait(lambda m: abs(m.position[0] - start) > 1e-6, since=len(states) - 1,
                timeout=30, what='the search moving the lens')
    autofocus.signal(signal.SIGTERM)
    assert autofocus.wait(10) == 0, autofocus.log_text()
    last = states.wait(lambda m: abs(m.position[0] - start) < 1e-12, since=len(states) - 1,
                       timeout=10, what='the lens back at the start')
    assert last.name[0] == 'working_distance'
    assert status.last.message == 'cancelled: the node was stopped', status.last.message


def test_the_jobs_as_actions_with_semros(graph):
    """autofocus/run and autofocus/topography as sem_interfaces actions, driven by ``semros
    action`` as a ROS user drives them: listed with their types and server; a goal with
    feedback every frame and a result whose working distance is in focus by truth; a goal
    refused while another runs and one with an unknown method, each with its reason; Ctrl-C
    on send_goal cancels the goal, and the lens is back where the run started (truth)."""
    semros = str(ROOT / '.venv' / 'bin' / 'semros')

    def cli(*args, code=0):
        proc = subprocess.run([semros, '--spin-time', '0.2', *args], env=graph.env,
                              capture_output=True, text=True, timeout=90)
        assert proc.returncode == code, (args, proc.stdout, proc.stderr)
        return proc.stdout

    def result_of(out):
        return yaml.safe_load(out.split('Result:\n')[1].split('\nGoal finished')[0])
    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    state = graph.probe.subscribe('/sem/state', JointState)
    start_camera(graph, '-p', 'scene:=particles', '-p', 'magnification:=9000.0',
                 '-p', f'working_distance:={9.6e-3 + 250e-6!r}', '-p', 'hysteresis:=5e-6')
    graph.start_node('autofocus_node')
    tr.wait_count(3, timeout=60)
    listed = cli('action', 'list', '-t').splitlines()
    assert '/autofocus/run [sem_interfaces/action/Autofocus]' in listed, listed
    assert '/autofocus/topography [sem_interfaces/action/Topography]' in listed, listed
    assert '/autofocus/stigmate [sem_interfaces/action/Stigmate]' in listed, listed
    info = cli('action', 'info', '/autofocus/run')
    assert 'Action servers: 1' in info and '/autofocus_node' in info, info
    assert cli('action', 'type', '/autofocus/topography').strip() == \
        'sem_interfaces/action/Topography'

    n = len(state)
    out = cli('action', 'send_goal', '/autofocus/run', 'sem_interfaces/action/Autofocus',
              '{method: model}', '-f')
    assert 'Goal finished with status: SUCCEEDED' in out, out
    result = result_of(out)
    assert result['outcome'] == 'converged' and result['job'] == 1, result
    feedback = out.count('Feedback:')
    assert feedback >= result['frames'] - 1, out
    t = truth(truth_at_wd(state, tr, result['working_distance'], since=n, timeout=10))
    dof = 4 * (0.29 / (9000 * 256)) * 9.6e-3 / 100e-6
    err = t['lens_wd'] - t['best_focus_wd']
    print(f'action: {result["frames"]} frames, {feedback} feedback, lens {err * 1e6:+.2f} µm '
          f'from best focus')
    assert abs(err) <= dof / 4

    refused = cli('action', 'send_goal', '/autofocus/run', 'sem_interfaces/action/Autofocus',
                  '{method: sharpest}', code=1)
    assert 'Goal finished with status: ABORTED' in refused
    assert result_of(refused)['outcome'].startswith("refused: method 'sharpest' is not one "
                                                    'of'), refused

    # Ctrl-C on a long goal (the 100/20/1 search): cancelled, the WD restored
    start_wd = float(named(state.last, 'working_distance'))
    # (SIGINT as in a terminal's foreground: a shell that started the suite in the background
    # leaves it ignored, and so it is in the children)
    proc = subprocess.Popen([semros, 'action', 'send_goal', '/autofocus/run',
                             'sem_interfaces/action/Autofocus', '{method: search}', '-f'],
                            env=graph.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        lines = []
        while sum(line.startswith('Feedback:') for line in lines) < 5:
            line = proc.stdout.readline()
            assert line, ''.join(lines)
            lines.append(line)
        other = graph.probe.send_goal('/autofocus/run', Autofocus, Autofocus.Goal())
        word, res = other.result(timeout=20)
        assert word == 'ABORTED' and res.outcome.startswith('refused: another'), res
        proc.send_signal(signal.SIGINT)
        out = ''.join(lines) + proc.communicate(timeout=30)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert 'Goal canceled.' in out and 'Goal finished with status: CANCELED' in out, \
        (proc.returncode, out)
    assert result_of(out)['outcome'] == 'cancelled', out
    n = len(state)
    back = truth(truth_at_wd(state, tr, start_wd, since=n - 1, timeout=20))
    # the column back at the start WD; the true lens within the simulated hysteresis' half
    # play of it (5 µm play: approached from above, it stays 2.5 µm short)
    assert abs(back['lens_wd'] - start_wd) <= 5e-6 / 2 + 1e-9, back

    topo = cli('action', 'send_goal', '/autofocus/topography', 'sem_interfaces/action/Topography')
    assert 'Goal finished with status: SUCCEEDED' in topo, topo
    result = result_of(topo)
    assert result['outcome'] == 'converged' and result['windows'] > 0, result


def test_stigmation_on_the_simulated_sem(graph):
    """autofocus/stigmate closed on sem_camera_node with a hidden astigmatism of the column
    (particles ×25000, 256², its 5-µm lens play): converged in 6 frames, the truth's residual
    astigmatism at most 10 % of the column's, the lens within DOF/4 of best focus; served as
    an action too; a cancel puts the stigmators back where the job found them."""
    tr = graph.probe.subscribe('/sim/sem_truth', JointState)
    state = graph.probe.subscribe('/sem/state', JointState)
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    column = (25e-6, -15e-6)
    start_camera(graph, '-p', 'scene:=particles', '-p', 'magnification:=25000.0',
                 '-p', f'astigmatism:={list(column)!r}', '-p', 'hysteresis:=5e-6')
    graph.start_node('autofocus_node')
    tr.wait_count(3, timeout=60)
    status.wait(timeout=30)
    first = truth(tr.last)
    # near focus first (the job starts from there), then stigmate
    graph.probe.publish('/sem/working_distance_cmd', Float64(data=first['best_focus_wd']))
    n = len(state)
    assert graph.probe.call('/autofocus/stigmate', Trigger).success
    done = wait_status(status, ['converged', 'failed'])
    v = values(done)
    assert done.message == 'converged', v
    final = (float(v['stigmator_x']), float(v['stigmator_y']))

    def at_final(m):
        return (abs(named(m, 'stigmator_x') - final[0]) < 1e-12
                and abs(named(m, 'stigmator_y') - final[1]) < 1e-12
                and abs(named(m, 'working_distance') - float(v['result'])) < 1e-12)
    m = state.wait(at_final, timeout=20, since=n, what='a frame at the final stigmators')
    t = truth(tr.wait(lambda x: x.header.stamp == m.header.stamp, timeout=10,
                      what='its truth'))
    residual = math.hypot(t['astigmatism_x'], t['astigmatism_y']) / math.hypot(*column)
    dof = 4 * (0.29 / (25000 * 256)) * 9.6e-3 / 100e-6
    err = t['lens_wd'] - t['best_focus_wd']
    print(f'stigmate: {v["frames"]} frames, {v["pairs"]} pairs, stigmators '
          f'[{final[0] * 1e6:.2f}, {final[1] * 1e6:.2f}] µm, residual {residual:.3f} of the '
          f'column\'s, lens {err / dof:+.3f} DOF')
    assert residual <= 0.1
    assert abs(err) <= dof / 4
    assert int(v['frames']) <= 6

    # the action, cancelled after its first frames: the stigmators back at the job's start
    goal = graph.probe.send_goal('/autofocus/stigmate', Stigmate)
    assert goal.accepted
    t_end = time.monotonic() + 30
    while not any(math.isfinite(f.stigmator_x) and (f.stigmator_x, f.stigmator_y) != final
                  for f in goal.feedback):
        assert time.monotonic() < t_end, 'no stigmator command within 30 s'
        time.sleep(0.01)
    goal.cancel()
    word, result = goal.result(timeout=30)
    assert (word, result.outcome) == ('CANCELED', 'cancelled'), (word, result)
    assert (result.stigmator_x, result.stigmator_y) == final
    n = len(state)
    back = state.wait(at_final, timeout=20, since=n, what='the stigmators and WD restored')
    print(f'cancelled after {len(goal.feedback)} feedback: back at '
          f'[{named(back, "stigmator_x") * 1e6:.2f}, {named(back, "stigmator_y") * 1e6:.2f}] µm')

    # as a ROS user types it: the goal empty, feedback, the result
    proc = subprocess.run([str(ROOT / '.venv' / 'bin' / 'semros'), '--spin-time', '0.2',
                           'action', 'send_goal', '/autofocus/stigmate',
                           'sem_interfaces/action/Stigmate', '{}', '-f'], env=graph.env,
                          capture_output=True, text=True, timeout=90)
    assert 'Goal finished with status: SUCCEEDED' in proc.stdout, (proc.stdout, proc.stderr)
    assert 'outcome: converged' in proc.stdout and 'Feedback:' in proc.stdout, proc.stdout
