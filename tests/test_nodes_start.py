"""scripts/run_node.sh starts each node; it answers on its status topic and stops on SIGINT."""

from __future__ import annotations

import signal
import time

import pytest
from diagnostic_msgs.msg import DiagnosticStatus

pytestmark = pytest.mark.graph

NODES = {
    'sem_camera_node': '/sem/status',
    'robot_driver_node': '/robot/status',
    'autofocus_node': '/autofocus/status',
    'visual_servo_node': '/visual_servo/status',
    'calibration_node': '/calibration/status',
}


@pytest.mark.parametrize('package', list(NODES))
def test_node_starts_reports_and_stops(graph, package):
    status = graph.probe.subscribe(NODES[package], DiagnosticStatus, latched=True)
    proc = graph.start_node(package)
    msg = status.wait(timeout=30, what=f'status from {package}')
    assert msg.message, 'status message names the state'
    assert proc.running()
    t0 = time.monotonic()
    proc.signal(signal.SIGINT)
    code = proc.wait(5.0)
    elapsed = time.monotonic() - t0
    assert code == 0, proc.log_text()
    assert elapsed < 2.0, f'{package} took {elapsed:.2f} s to stop'


def test_run_node_rejects_unknown_package(graph):
    proc = graph.start_node('no_such_node')
    assert proc.wait(10) == 2
    assert 'no executable' in proc.log_text()
