"""depth_control over ROS, on the simulated robot: the approach in ROS time, judged by the
robot's true joints (a depth "sensor" fed from them stands for the autofocus tracking)."""

from __future__ import annotations

import signal
import threading
import time

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from sem_experiments.steps import job_number, values
from sem_ros.conversions import to_stamp

pytestmark = pytest.mark.graph
DOF = 26e-6
START = 9.5e-3                   # the object's depth at j3 = 0 [m]; j3 + = deeper


class TrueDepth:
    """Publishes /autofocus/depth_fit at 10 Hz: the object's true depth (START + true j3)
    0.3 s late, as a tracker lags a moving object."""

    def __init__(self, graph, true_q, lag: float = 0.3):
        self.graph, self.true_q, self.lag = graph, true_q, lag
        graph.probe.publisher('/autofocus/depth_fit', Range)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        history: list[tuple[float, float]] = []
        while not self._stop.wait(0.1):
            if not self.true_q.messages:
                continue
            now = time.time()
            history.append((now, START + self.true_q.last.position[2]))
            old = [d for t, d in history if t <= now - self.lag]
            if old:
                msg = Range(range=old[-1])
                msg.header.stamp = to_stamp(int(now * 1e9))
                self.graph.probe.publish('/autofocus/depth_fit', msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)



def ended(status, before: int, timeout: float) -> DiagnosticStatus:
    return status.wait(lambda m: job_number(m) > before and
                       m.message.startswith(('done', 'failed')), since=0, timeout=timeout,
                       what='the approach ended')


def test_the_approach_lands_on_the_near_edge_of_the_dof_and_a_cancel_holds_the_robot(graph):
    """Refused until reference_depth and dof are set; then in passes (fast, stopped DOF/2 short,
    then slow) the true depth ends within 1.5 µm of the target (tolerance 1 µm, a 0.3 s late
    sensor); a second approach cancelled while lowering sends zero and the robot holds; the
    outcome stays on the latched status; SIGTERM exits 0.

    The fast pass at 10 µm/s: the sensor's 0.3 s, its 0.1 s period and the node's reaction
    carry the robot ~5 µm past its DOF/2 (13 µm) stop. At 20 µm/s a loaded CI machine's
    delays carried it the whole 13 µm, onto the target in one pass."""
    true_q = graph.probe.subscribe('/sim/joint_states', JointState)
    status = graph.probe.subscribe('/depth_control/status', DiagnosticStatus, latched=True)
    cmds = graph.probe.subscribe('/velocity_controller/commands', Float64MultiArray)
    graph.start_node('robot_driver_node')
    node = graph.start_node('depth_control', '-p', 'settle_fits:=3', '-p', 'gain:=2.0',
                            '-p', 'max_speed:=10e-6', '-p', 'stale:=1.0')
    status.wait(timeout=30, what='depth control status')
    true_q.wait_count(5, timeout=30)
    sensor = TrueDepth(graph, true_q)
    try:
        res = graph.probe.call('/depth_control/approach', Trigger)
        assert not res.success and 'reference_depth and dof' in res.message, res.message
        for r in graph.probe.set_parameters('/depth_control', reference_depth=9.6e-3, dof=DOF):
            assert r.successful, r.reason
        before = job_number(status.last)
        t_end = time.monotonic() + 30.0
        while True:          # the probe may see joint_states before the node has matched them
            res = graph.probe.call('/depth_control/approach', Trigger)
            if res.success or 'no joint_states' not in res.message or \
                    time.monotonic() > t_end:
                break
            time.sleep(0.2)
        assert res.success, res.message
        end = ended(status, before, 90)
        depth = START + true_q.last.position[2]
        target = 9.6e-3 - DOF / 2
        print(f'{end.message}; true depth {(depth - target) * 1e6:+.2f} µm from the target; '
              f'passes {values(end)["pass_estimates"]}')
        assert end.message.startswith('done'), end.message
        assert abs(depth - target) < 1.5e-6
        assert int(values(end)['passes']) >= 2
        assert not any(cmds.last.data)                          # it ended with a zero

        # a farther reference; cancelled while lowering: zero sent, the robot holds
        for r in graph.probe.set_parameters('/depth_control', reference_depth=9.8e-3):
            assert r.successful, r.reason
        before = job_number(status.last)
        assert graph.probe.call('/depth_control/approach', Trigger).success
        status.wait(lambda m: m.message == 'lowering', since=0, timeout=30, what='lowering')
        time.sleep(0.5)
        n = len(cmds)
        res = graph.probe.call('/depth_control/cancel', Trigger)
        assert res.success and res.message == 'approach cancelled'
        end = ended(status, before, 10)
        assert end.message == 'failed: cancelled'
        cmds.wait(lambda m: not any(m.data), since=n, timeout=5, what='a zero velocity')
        time.sleep(0.5)
        k = len(true_q)
        true_q.wait_count(k + 20, timeout=10)
        held = [m.position[2] for m in true_q.messages[k:]]
        assert max(held) - min(held) < 1e-9, 'the robot moves on after the cancel'
        late = graph.probe.subscribe('/depth_control/status', DiagnosticStatus, latched=True)
        assert late.wait(timeout=10).message == 'failed: cancelled'    # a late subscriber
    finally:
        sensor.close()
    node.signal(signal.SIGTERM)
    assert node.wait(10) == 0, node.log_text()


def test_an_approach_without_depth_fits_fails_and_moves_nothing(graph):
    """No tracking: the job measures, hears nothing for ``silence`` s and fails saying so;
    no velocity other than zero was sent."""
    status = graph.probe.subscribe('/depth_control/status', DiagnosticStatus, latched=True)
    cmds = graph.probe.subscribe('/velocity_controller/commands', Float64MultiArray)
    graph.start_node('robot_driver_node')
    graph.start_node('depth_control', '-p', 'reference_depth:=9.6e-3', '-p', f'dof:={DOF}',
                     '-p', 'silence:=2.0')
    status.wait(timeout=30, what='depth control status')
    res = graph.probe.call('/depth_control/approach', Trigger)
    for _ in range(20):                      # the driver's joint_states may come a bit later
        if res.success or 'joint_states' not in res.message:
            break
        time.sleep(0.5)
        res = graph.probe.call('/depth_control/approach', Trigger)
    assert res.success, res.message
    end = ended(status, 0, 15)
    assert end.message.startswith('failed: no depth fit for'), end.message
    assert all(not any(m.data) for m in cmds.messages)
