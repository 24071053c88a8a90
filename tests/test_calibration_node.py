"""calibration_node over ROS: solve on a data set file (acquisition is not implemented yet)."""

from __future__ import annotations

from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from std_srvs.srv import Trigger

from calibration_node.point_link import open_loop_error, save_dataset, synthetic_dataset
from sem_core.kinematics import KinematicModel

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]


def test_solve_service_calibrates_from_a_dataset_file(graph, tmp_path):
    true = KinematicModel.load(ROOT / 'config' / 'robot_true.yaml')
    save_dataset(tmp_path / 'd.csv', synthetic_dataset(true, 40, seed=8))
    status = graph.probe.subscribe('/calibration/status', DiagnosticStatus, latched=True)
    model_file = tmp_path / 'model.yaml'
    graph.start_node('calibration_node', '-p', f'dataset_file:={tmp_path / "d.csv"}',
                     '-p', f'model_file:={model_file}', '-p', f'report_dir:={tmp_path / "r"}')
    status.wait(timeout=30)
    res = graph.probe.call('/calibration/solve', Trigger)
    assert res.success, res.message
    done = status.wait(lambda m: m.message in ('solved',) or m.message.startswith('failed'),
                       since=len(status) - 1, timeout=60, what='solved')
    assert done.message == 'solved', done.message
    values = {kv.key: kv.value for kv in done.values}
    assert int(values['configurations_done']) == 40
    assert open_loop_error(KinematicModel.load(model_file), true) < 1e-6
    assert (tmp_path / 'r' / 'report.md').exists()
    # not implemented parts refuse clearly; a missing data set is refused
    acq = graph.probe.call('/calibration/acquire', Trigger)
    assert not acq.success and 'not implemented' in acq.message
    ok = graph.probe.set_parameters('/calibration_node', dataset_file=str(tmp_path / 'no.csv'))
    assert ok[0].successful
    bad = graph.probe.call('/calibration/solve', Trigger)
    assert not bad.success and 'No such file' in bad.message
