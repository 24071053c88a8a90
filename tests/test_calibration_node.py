"""calibration_node over ROS: solve on a data set file; the acquisition, solve and open-loop
validation on the simulated graph (the calibration experiment's start-up, shortened)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.srv import GetParameters
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from calibration_node.point_link import (
    PAPER_RANGES,
    open_loop_error,
    save_dataset,
    synthetic_dataset,
)
from sem_core.kinematics import KinematicModel
from sem_experiments.steps import values
from sem_interfaces.action import OpenLoopValidation, PointLinkAcquisition, PointLinkSolve

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]

JOINTS = ['j1', 'j2', 'j3', 'j4', 'j5', 'j6']      # the robot model's joint names


def test_solve_service_calibrates_from_a_dataset_file(graph, tmp_path):
    true = KinematicModel.load(ROOT / 'config' / 'robot_true.yaml')
    save_dataset(tmp_path / 'd.csv', synthetic_dataset(true, 40, seed=8), JOINTS)
    status = graph.probe.subscribe('/calibration/status', DiagnosticStatus, latched=True)
    model_file = tmp_path / 'model.yaml'
    graph.start_node('calibration_node', '-p', f'dataset_file:={tmp_path / "d.csv"}',
                     '-p', f'model_file:={model_file}', '-p', f'report_dir:={tmp_path / "r"}')
    status.wait(timeout=30)
    # (created early: a message published right after a publisher is created may be lost
    # before the node's subscription has matched it)
    configs = graph.probe.publisher('/calibration/configuration', JointState)
    res = graph.probe.call('/calibration/solve', Trigger)
    assert res.success, res.message
    done = status.wait(lambda m: m.message in ('solved',) or m.message.startswith('failed'),
                       since=len(status) - 1, timeout=60, what='solved')
    assert done.message == 'solved', done.message
    values = {kv.key: kv.value for kv in done.values}
    assert int(values['configurations_done']) == 40
    assert open_loop_error(KinematicModel.load(model_file), true) < 1e-6
    assert (tmp_path / 'r' / 'report.md').exists()
    # without joint states there is nothing to acquire; a missing data set is refused
    acq = graph.probe.call('/calibration/acquire', Trigger)
    assert not acq.success and 'joint_states' in acq.message
    ok = graph.probe.set_parameters('/calibration_node', dataset_file=str(tmp_path / 'no.csv'))
    assert ok[0].successful
    bad = graph.probe.call('/calibration/solve', Trigger)
    assert not bad.success and 'No such file' in bad.message

    # the same jobs as actions: a goal's result carries the status' figures, a refusal its
    # reason, a cancel ends the job as CANCELED
    word, res = graph.probe.send_goal('/calibration/solve', PointLinkSolve).result()
    assert word == 'ABORTED' and res.outcome.startswith('refused: ') and \
        'No such file' in res.outcome, res
    graph.probe.set_parameters('/calibration_node', dataset_file=str(tmp_path / 'd.csv'))
    n = len(status)
    word, res = graph.probe.send_goal('/calibration/solve', PointLinkSolve).result()
    last = {kv.key: kv.value for kv in status.wait(lambda m: m.message == 'solved', since=n,
                                                    timeout=10).values}
    assert word == 'SUCCEEDED' and res.outcome == 'solved', res
    assert res.configurations_used == 40 and res.model_file == str(model_file)
    assert res.rms_residual == float(last['rms_residual']) and res.solve_seconds > 0
    word, res = graph.probe.send_goal('/calibration/validate', OpenLoopValidation).result()
    assert (word, res.outcome) == ('ABORTED', 'refused: no joint_states yet'), res

    out = tmp_path / 'collected.csv'
    graph.probe.set_parameters('/calibration_node', acquire_from='topic', n_configurations=3,
                               dataset_file=str(out))
    run = graph.probe.send_goal('/calibration/acquire', PointLinkAcquisition)
    run.wait_feedback(1)          # the job started (the goal is answered just before)
    for k in range(3):
        configs.publish(JointState(name=JOINTS, position=[1e-6 * k, 0.0, 0.0, 0.1, 0.0, 0.0]))
        time.sleep(0.2)
    word, res = run.result(timeout=30)
    assert word == 'SUCCEEDED' and res.outcome.startswith('acquired: 3 of 3'), res
    assert res.configurations_done == 3 and res.dataset_file == str(out) and out.is_file()
    assert run.feedback and run.feedback[-1].configurations_total == 3
    run = graph.probe.send_goal('/calibration/acquire', PointLinkAcquisition)
    run.wait_feedback(1)
    assert run.cancel().goals_canceling
    word, res = run.result(timeout=30)
    assert (word, res.outcome) == ('CANCELED', 'cancelled'), res


def test_a_cancel_right_after_acquire_keeps_its_bag(graph, tmp_path):
    """/calibration/cancel within a second of /calibration/acquire: the recorder the acquire
    started is still importing Python then, and a SIGINT there killed it without a bag; the
    node now waits for the bag's directory before it stops the recorder, in a worker thread:
    the cancel answers at once, the status says ``bag: closing`` and then ``closed``, and a
    new acquire is refused meanwhile."""
    status = graph.probe.subscribe('/calibration/status', DiagnosticStatus, latched=True)
    joints = graph.probe.publisher('/joint_states', JointState)
    graph.start_node('calibration_node', '-p', f'bag_dir:={tmp_path / "bag"}',
                     '-p', f'dataset_file:={tmp_path / "d.csv"}', name='calibration')
    status.wait(timeout=30)
    msg = JointState(name=['j1', 'j2', 'j3', 'j4', 'j5', 'j6'], position=[0.0] * 6)
    t_end = time.monotonic() + 30.0
    while True:                                     # until the node has joint_states
        joints.publish(msg)
        res = graph.probe.call('/calibration/acquire', Trigger)
        if res.success or 'joint_states' not in res.message:
            break
        assert time.monotonic() < t_end, res.message
        time.sleep(0.2)
    assert res.success, res.message
    t0 = time.monotonic()
    res = graph.probe.call('/calibration/cancel', Trigger, timeout=30.0)
    answered = time.monotonic() - t0
    assert res.success and res.message == 'acquiring cancelled', res.message
    again = graph.probe.call('/calibration/acquire', Trigger)
    closed = status.wait(lambda m: values(m).get('bag') == 'closed', since=0, timeout=30,
                         what='the bag closed')
    print(f'cancel answered in {answered:.2f} s; a new acquire meanwhile: {again.message}')
    assert answered < 1.0
    assert not again.success and 'still closing' in again.message, again.message
    assert closed.message == 'cancelled', closed.message
    assert (tmp_path / 'bag' / 'metadata.yaml').is_file(), \
        (tmp_path / 'bag.log').read_text() if (tmp_path / 'bag.log').exists() else 'no log'
    assert 'the recorder exited' not in graph.processes.processes[-1].log_text()


@pytest.mark.timeout(720)
def test_acquisition_solve_and_validation_on_the_simulated_graph(graph, tmp_path):
    """18 configurations over half the paper's ranges at real-time factor 8 (3 frames to
    converge, 10 averaged): the CSV and the bag are written, the calibrated model is ≥ 10 ×
    better than the nominal one in open loop over the full ranges (against the simulator's
    truth), and the open-loop rotation with it (sinusoids of 60 s over the full ranges) drifts
    ≥ 10 × less than the nominal model's open-loop error. The acquisition (of 22) is
    cancelled in the leg after its 18th recorded configuration: the robot holds, the data set
    keeps what was recorded and is what the solve uses.

    10 averaged frames (5 s): the depth residual recorded is the last autofocus/depth_fit, a
    parabola through the last 10 depth samples (10 s); with 5 frames the recorded depths were
    3-5 µm off the truth (std over a run) against 0.7-0.8 µm in the experiment (20 frames).

    Half ranges: consecutive configurations of the design are then as close as the 50 of the
    experiment (≈ 4° of the rotation stage instead of ≈ 9°), so the first legs, driven by the
    nominal model, keep the sphere in view and each configuration takes ≈ 7 s instead of ≈ 20 s.
    The solution still extrapolates to the full ranges (3-8 µm in a ROS-free probe of 16
    configurations with 0.2 µm / 1.5 µm noise, against 892 µm nominal).

    Factor 8 rather than 4: the test took 89 and 93 s instead of 158 s, the calibrated open
    loop 6.45 and 9.36 µm instead of 3.35 µm (2026-12-18): still below a tenth of the nominal
    model's 892.7 µm."""
    from calibration_node.point_link import load_dataset
    from sem_core.bag import BagReader
    from sem_experiments.calibration import (
        call,
        global_focus,
        number,
        solve,
        start_graph,
        validate,
        wait_state,
    )

    half = [float(r) / 2 for r in PAPER_RANGES]
    st = start_graph(graph, tmp_path, 22, 8.0, extra={'calibration_node': [
        '-p', f'ranges:={half!r}', '-p', 'converge_frames:=3', '-p', 'average_frames:=10',
        '-p', 'validate_period:=60.0', '-p', 'validate_nominal:=false']})
    for node, inbox in st.items():
        inbox.wait(timeout=90, what=f'status of {node}')
    wait_state(st['sem_camera_node'], lambda m: number(m, 'frames') >= 5, 120, 'frames', 0)
    global_focus(graph, st, print)
    cal = st['calibration_node']
    n0 = len(cal)
    print(call(graph, '/calibration/acquire', retry_on='no joint_states'))

    def eighteen(m) -> bool:           # recorded; a configuration skipped (a loaded CI
        return not m.message.startswith('acquiring') or \
            number(m, 'configurations_done') >= 18       # machine skipped 3 of 18) is extra

    # /calibration/cancel in the leg after the 18th record: the robot halts and holds,
    # what was recorded stays in the data set, the bag is closed
    started = wait_state(cal, lambda m: m.message.startswith('acquiring'), 60,
                         'acquisition start', n0)
    last = wait_state(cal, eighteen, 600, '18 configurations', cal.messages.index(started))
    assert last.message.startswith('acquiring'), (last.message, dict(values(last)))
    joints = graph.probe.subscribe('/joint_states', JointState)
    res = graph.probe.call('/calibration/cancel', Trigger)
    assert res.success and res.message == 'acquiring cancelled', res.message
    end = wait_state(cal, lambda m: not m.message.startswith('acquiring'), 30, 'the cancel',
                     cal.messages.index(last))
    assert end.message == 'cancelled', end.message
    wait_state(cal, lambda m: values(m).get('bag') == 'closed', 30, 'the bag closed',
               cal.messages.index(end))
    request = GetParameters.Request(names=['use_depth'])   # hold_depth: put back on cancel
    t_end = time.monotonic() + 5.0
    while not graph.probe.call('/visual_servo_node/get_parameters', GetParameters,
                               request).values[0].bool_value:
        assert time.monotonic() < t_end, 'the servo\'s depth axis is still held'
        time.sleep(0.1)
    # while the servo's depth axis is held its error reads 0: the status shows the depth
    # measured for the record instead
    shown = [number(m, 'depth_error') for m in cal.messages[cal.messages.index(started):]
             if m.message.startswith('acquiring') and values(m).get('depth_axis') == 'held']
    assert shown and not any(v == 0.0 for v in shown), shown
    done = int(number(end, 'configurations_done'))
    print(f'cancelled after {done} configurations ({int(number(end, "skipped"))} skipped)')
    for proc in graph.processes.processes:
        if proc.name == 'calibration_node':
            print(*[line for line in proc.log_text().splitlines() if 'skipped' in line
                    and 'recorded' not in line], sep='\n')
    assert done >= 18, done                            # the solver needs > 15
    q = load_dataset(tmp_path / 'point_link.csv', JOINTS)
    assert q.shape == (done, 6)
    joints.wait_count(len(joints) + 10, timeout=30)        # the stop has reached the axes
    held = np.array(joints.last.position)
    joints.wait_count(len(joints) + 40, timeout=60)        # 2 s of joint_states later
    moved = np.abs(np.array(joints.last.position) - held)
    assert np.all(moved[:3] < 0.05e-6) and np.all(moved[3:] < 1e-5), moved
    with BagReader(tmp_path / 'bag') as bag:
        counts = {t.name: t.count for t in bag.topics()}
    for topic in ('/joint_states', '/sem/image', '/visual_servo/error', '/autofocus/depth',
                  '/joint_trajectory_controller/joint_trajectory', '/calibration/status'):
        assert counts.get(topic, 0) > 0, (topic, counts)
    solved = solve(graph, st, print)
    assert 0.0 < solved['solve_s'] < 10.0, solved        # the solver's own time, reported
    true = KinematicModel.load(ROOT / 'config' / 'robot_true.yaml')
    nominal = KinematicModel.load(ROOT / 'config' / 'robot_nominal.yaml')
    err = open_loop_error(KinematicModel.load(tmp_path / 'robot_calibrated.yaml'), true)
    err0 = open_loop_error(nominal, true)
    print(f'open-loop error (truth): nominal {err0 * 1e6:.1f} µm, calibrated {err * 1e6:.2f} µm '
          f'from {solved["configurations_used"]} configurations')
    assert err * 10 <= err0
    ok = graph.probe.set_parameters('/calibration_node', ranges=PAPER_RANGES.tolist())
    assert ok[0].successful, ok[0].reason
    drift = validate(graph, st, print)          # the calibrated model only (the nominal
    assert drift['open_loop_max_error_calibrated_m'] * 10 < err0   # one drifts ~940 µm)
    assert (tmp_path / 'report' / 'open_loop_drift.png').exists()




def test_a_servo_that_dies_during_an_acquisition_ends_it_at_once(graph, tmp_path):
    """The probe stands in for the servo (its two services and its status at 10 Hz) and the
    robot's stop service; its status stops in the middle of the acquisition's re-centring, as
    a killed servo's would: the job fails saying so within seconds (not after the 60 s step
    timeout), and holds the robot."""
    from diagnostic_msgs.msg import KeyValue
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_srvs.srv import SetBool

    from sem_experiments.steps import call
    status = graph.probe.subscribe('/calibration/status', DiagnosticStatus, latched=True)
    joints = graph.probe.publisher('/joint_states', JointState)
    servo_status = graph.probe.publisher('/visual_servo/status', DiagnosticStatus, qos=QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    stops: list[float] = []

    def answer(request, response):
        response.success, response.message = True, 'ok'
        return response

    def stop(request, response):
        stops.append(time.monotonic())
        response.success = True
        return response
    with graph.probe._lock:
        node = graph.probe.node
        services = [node.create_service(Trigger, '/visual_servo/set_reference', answer),
                    node.create_service(SetBool, '/visual_servo/enable', answer),
                    node.create_service(Trigger, '/robot/stop', stop)]
    graph.start_node('calibration_node', '-p', 'use_autofocus:=false',
                     '-p', f'dataset_file:={tmp_path / "d.csv"}', name='calibration')
    status.wait(timeout=30)
    servo_alive, done = threading.Event(), threading.Event()
    servo_alive.set()

    def beat():
        q = JointState(name=['j1', 'j2', 'j3', 'j4', 'j5', 'j6'], position=[0.0] * 6)
        servoing = DiagnosticStatus(message='servoing', values=[
            KeyValue(key='reference', value='True'), KeyValue(key='error_px', value='5.0')])
        while not done.is_set():
            joints.publish(q)
            if servo_alive.is_set():
                servo_status.publish(servoing)
            time.sleep(0.1)
    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        call(graph, '/calibration/acquire', retry_on='joint_states', patience=30.0)
        n0 = len(status)
        time.sleep(2.0)                              # re-centring, waiting for convergence
        assert status.last.message.startswith('acquiring'), status.last.message
        servo_alive.clear()
        t_dead = time.monotonic()
        end = status.wait(lambda m: not m.message.startswith('acquiring'), since=n0,
                          timeout=20, what='the end of the acquisition')
        took = time.monotonic() - t_dead
        print(f'servo silent: {end.message} after {took:.1f} s; robot/stop called '
              f'{len(stops)} times')
        assert end.message.startswith('failed: visual servo: no status for'), end.message
        assert took < 10.0                           # 3 s of silence, not the step timeout
        t_stop = time.monotonic() + 5.0
        while not stops and time.monotonic() < t_stop:
            time.sleep(0.05)
        assert stops, 'the robot was not held'
    finally:
        done.set()
        thread.join(2.0)
        with graph.probe._lock:
            for srv in services:
                graph.probe.node.destroy_service(srv)
