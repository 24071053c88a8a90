"""autofocus_node on a second SEM that speaks the contract (``sem_experiments.other_sem``).

That instrument shares no code with sem_camera_node: its own sample, blur law (a disc, 1.3×
the nominal aperture's), noise, lens play, a WD rounded to 0.5 µm and a linear focus-step map
of 54 µm per step, ×2000 at 256² (DOF 121 µm by the node's 4 px W/A), no ``/sim/*``; here at
40 frames/s (Adam from 5 DOF took 130–440 samples, each two frames: 56 s at 20 frames/s).
The tests know its hidden best focus (a parameter of the instrument) and judge the node by
it; the node sees only the contract.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sem_experiments.steps import autofocus_job, job_number, values

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
BEST = 12.1e-3                                    # the instrument's hidden best focus [m]
DOF = 4 * 0.25e-6 * BEST / 100e-6                 # the node's DOF there: 121 µm


def wd_of(msg: JointState) -> float:
    return dict(zip(msg.name, msg.position, strict=True))['working_distance']


def start(graph, *sem_args, autofocus=()):
    """The other SEM at BEST + 5 DOF and an autofocus node; (status, state) inboxes."""
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    state = graph.probe.subscribe('/sem/state', JointState)
    graph.probe.publisher('/sem/working_distance_cmd', Float64)
    camera = graph.processes.start('other_sem', [str(ROOT / '.venv' / 'bin' / 'python'), '-m',
                                        'sem_experiments.other_sem',
                                        '--ros-args', '-p', f'best_focus:={BEST!r}',
                                        '-p', f'working_distance:={BEST + 5 * DOF!r}',
                                        '-p', 'frame_rate:=40.0', *sem_args])
    graph.start_node('autofocus_node', *autofocus)
    state.wait_count(5, timeout=60)
    status.wait(lambda m: m.message == 'idle', timeout=30)
    return status, state, camera


def move_to(graph, state, wd: float) -> None:
    """Put the instrument at ``wd`` (its rounding of it) and wait until its state shows it."""
    for _ in range(3):
        graph.probe.publish('/sem/working_distance_cmd', Float64(data=wd))
        try:
            state.wait(lambda m: abs(wd_of(m) - wd) < 1e-6, since=len(state) - 1, timeout=3,
                       what=f'the instrument at {wd * 1e3:.4f} mm')
            return
        except AssertionError:
            continue
    raise AssertionError(f'the instrument did not go to {wd * 1e3:.4f} mm')


@pytest.mark.parametrize('law', ['model', 'servo', 'search', 'adam'])
def test_every_law_converges_on_another_sem(graph, law):
    status, state, _ = start(graph, autofocus=('-p', f'method:={law}'))
    for side in (+1, -1):
        move_to(graph, state, BEST + side * 5 * DOF)
        t0 = time.monotonic()
        done = autofocus_job(graph, status, f'{law} from {side * 5:+d} DOF', timeout=90)
        took = time.monotonic() - t0
        assert done.message == 'converged', (done.message, values(done))
        time.sleep(0.3)
        final = wd_of(state.last)
        v = values(done)
        print(f'{law} from {side * 5:+d} DOF: {v["frames"]} samples, {v["frames_seen"]} '
              f'frames, {took:.1f} s; WD {(final - BEST) * 1e6:+.1f} µm from best focus '
              f'(DOF/4 {DOF / 4 * 1e6:.1f} µm)')
        assert abs(final - BEST) <= DOF / 4


def test_a_frozen_instrument_ends_in_failure_within_the_timeout(graph):
    """It takes every command and applies none: the run must not wait for it."""
    status, _, _ = start(graph, '-p', 'frozen:=true', autofocus=('-p', 'timeout:=20.0'))
    t0 = time.monotonic()
    done = autofocus_job(graph, status, 'autofocus on a frozen instrument', timeout=30)
    took = time.monotonic() - t0
    print(f'{done.message} ({took:.1f} s)')
    assert done.message.startswith('failed: the instrument did not apply'), done.message
    assert took < 20.0
    assert values(done)['result'] == 'nan'


def test_a_flat_image_ends_in_failure(graph):
    status, state, _ = start(graph, '-p', 'flat:=true')
    done = autofocus_job(graph, status, 'autofocus on a flat image', timeout=60)
    print(done.message, values(done)['frames'])
    assert done.message.startswith('failed: '), done.message
    time.sleep(0.5)
    assert wd_of(state.last) == pytest.approx(BEST + 5 * DOF, abs=1e-6)   # back at the start


def test_a_silent_camera_times_the_run_out_and_focus_steps_of_another_map_are_refused(graph):
    """The instrument maps focus steps its own way: commanded as steps, the servo law ends
    with that reason. Then the camera dies mid-run: the run ends at its time-out, with no
    frame to wait for, and its outcome is still there for a subscriber that comes later."""
    status, _, camera = start(graph, autofocus=('-p', 'method:=servo', '-p', 'timeout:=6.0',
                                                '-p', 'use_focus_steps:=true'))
    done = autofocus_job(graph, status, 'servo on focus steps', timeout=30)
    print(done.message)
    assert done.message.startswith('failed: the instrument puts focus step')
    assert 'set use_focus_steps false' in done.message
    assert graph.probe.set_parameters('/autofocus_node', use_focus_steps=False,
                                      max_wd_step=20e-6)[0].successful  # a slow run
    before = job_number(status.last)
    assert graph.probe.call('/autofocus/run', Trigger).success
    status.wait(lambda m: job_number(m) > before and m.message == 'running', timeout=10)
    camera.stop()                                      # the camera goes
    t0 = time.monotonic()
    done = status.wait(lambda m: job_number(m) > before and m.message.startswith('failed'),
                       since=len(status) - 1, timeout=20, what='the time-out')
    print(f'{done.message} ({time.monotonic() - t0:.1f} s after the camera stopped)')
    assert done.message.startswith('failed: timeout after 6 s')
    time.sleep(1.0)
    late = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    assert late.wait(timeout=10).message == done.message        # a late subscriber sees it
