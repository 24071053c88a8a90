"""scripts/run_node.sh starts each node; it answers on its status topic and stops on SIGINT."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticStatus

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]

NODES = {
    'sem_camera_node': '/sem/status',
    'robot_driver_node': '/robot/status',
    'autofocus_node': '/autofocus/status',
    'visual_servo_node': '/visual_servo/status',
    'calibration_node': '/calibration/status',
    'sem_dashboard': '/dashboard/status',
    'sem_foxglove_bridge': '/foxglove_bridge/status',
}
# servers on a free port (their defaults, 8080 and 8765, may be taken on a shared machine)
ARGS = {'sem_dashboard': ('-p', 'port:=0'), 'sem_foxglove_bridge': ('-p', 'port:=0')}


@pytest.mark.parametrize('package', list(NODES))
def test_node_starts_reports_and_stops(graph, package):
    status = graph.probe.subscribe(NODES[package], DiagnosticStatus, latched=True)
    proc = graph.start_node(package, *ARGS.get(package, ()))
    msg = status.wait(timeout=30, what=f'status from {package}')
    assert msg.message, 'status message names the state'
    assert proc.running()
    # SIGINT alone stops it, cleanly: no escalation to SIGTERM within the 5 s grace
    result = proc.stop(timeout=5.0)
    print(f'{package} stopped in {result.seconds:.2f} s')
    assert result.signal_used == 'SIGINT' and result.returncode == 0, (result, proc.log_text())


def test_run_node_rejects_unknown_package(graph):
    proc = graph.start_node('no_such_node')
    assert proc.wait(10) == 2
    assert 'no executable' in proc.log_text()


def test_a_command_line_value_of_the_wrong_type_stops_the_start(graph):
    """rcl drops a ``-p`` of the wrong type without a word when the node's parameter file
    also sets it (``-p magnification:=abc`` started the camera at ×8300): refused, exit 2."""
    proc = graph.start_node('sem_camera_node', '-p', 'magnification:=abc')
    assert proc.wait(20) == 2
    assert '-p magnification:=abc is not a number' in proc.log_text(), proc.log_text()
    ok = graph.start_node('robot_driver_node', '-p', 'command_timeout:=5e-2', name='robot')
    status = graph.probe.subscribe('/robot/status', DiagnosticStatus, latched=True)
    status.wait(timeout=30, what='the robot with a -p in 5e-2 notation')   # YAML 1.1: str
    assert ok.running()


def test_parameter_mistakes_stop_the_start_and_an_integer_is_a_double(graph, tmp_path):
    """A misspelt name (``-p methd:=model`` ran with the default) or one in a parameter file
    stops the start naming the valid ones; ``-p width:=256.0`` (rcl dropped it where the
    file sets ``width``) is refused with the same line with and without the file; ``-p
    timeout:=5`` (rcl: an integer; exit 2 before) is the double 5.0."""
    from rcl_interfaces.srv import GetParameters

    misspelt = graph.start_node('autofocus_node', '-p', 'methd:=model', name='misspelt')
    assert misspelt.wait(30) == 2
    line = misspelt.log_text()
    assert 'unknown parameter methd (from a parameter file or -p); valid:' in line, line
    assert ' method,' in line and ' timeout' in line
    bad_file = tmp_path / 'autofocus.yaml'
    bad_file.write_text('/**:\n  ros__parameters:\n    tmeout: 5.0\n    rois: [1]\n')
    in_file = graph.start_node('autofocus_node', '--params-file', str(bad_file), name='file')
    assert in_file.wait(30) == 2
    assert 'unknown parameters rois, tmeout' in in_file.log_text(), in_file.log_text()
    for label, env in (('with', None), ('without', {'SEM_PARAMS_FILE': ''})):
        proc = graph.start_node('sem_camera_node', '-p', 'width:=256.0', name=f'width_{label}',
                                env=env)
        assert proc.wait(30) == 2, label
        assert 'parameter width: -p width:=256.0 is not an integer' in proc.log_text(), \
            (label, proc.log_text())
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    graph.start_node('autofocus_node', '-p', 'timeout:=5', name='integer')
    status.wait(timeout=30, what='autofocus started with -p timeout:=5')
    got = graph.probe.call('/autofocus_node/get_parameters', GetParameters,
                           GetParameters.Request(names=['timeout'])).values[0]
    assert got.double_value == 5.0


def test_parameter_files_then_the_callers_overrides(graph):
    """run_node.sh: the node's defaults file, then the caller's files, then the caller's
    ``-p`` assignments, each winning over the one before — every parameter file in config/
    holds one ``/**`` block for it (rcl applies a node-named block after ``/**`` whatever the
    order of the arguments, and a ``-p`` is a ``/**`` assignment)."""
    import yaml
    from rcl_interfaces.srv import GetParameters

    files = [p for p in sorted((ROOT / 'config').rglob('*.yaml'))
             if 'ros__parameters' in p.read_text()]          # (scenes are templates)
    assert len(files) >= 10
    for path in files:
        doc = yaml.safe_load(path.read_text())
        assert list(doc) == ['/**'], f'{path.relative_to(ROOT)}: blocks {list(doc)}'

    status = graph.probe.subscribe('/sem/status', DiagnosticStatus, latched=True)
    graph.start_node('sem_camera_node', '--params-file',
                     str(ROOT / 'config/calibration_experiment/sem_camera_node.yaml'),
                     '-p', 'use_sim_time:=false', '-p', 'height:=128')
    status.wait(timeout=30, what='camera status')
    names = ['height', 'magnification', 'robot_base_pose', 'collection']
    got = graph.probe.call('/sem_camera_node/get_parameters', GetParameters,
                           GetParameters.Request(names=names)).values
    values = dict(zip(names, got, strict=True))
    assert values['height'].integer_value == 128                      # the caller's -p
    assert values['magnification'].double_value == 4000.0             # the caller's file
    assert list(values['robot_base_pose'].double_array_value)[4] == \
        pytest.approx(math.pi / 2)                                    # config/NODE.yaml
    assert values['collection'].double_value == 0.5                   # the node's default
