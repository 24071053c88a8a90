"""calibration_node: point-link calibration.

Today: ``/calibration/solve`` calibrates from the data set ``dataset_file`` (the CSV of
INTERFACES.md, from an acquisition or any other source) with the ROS-free solver of
``calibration_node.point_link`` in a worker thread, writes ``model_file`` (with its
calibration section) and a report into ``report_dir``, and reports the results on
``/calibration/status``. ``/calibration/acquire`` and ``/calibration/validate`` (the
acquisition with the visual servo and autofocus, and the open-loop rotation) are not
implemented yet and say so.
"""

from __future__ import annotations

import math
import sys

from rclpy.node import Node
from std_srvs.srv import Trigger

from calibration_node.cli import calibrated_model, write_report
from calibration_node.point_link import DatasetError, PointLinkSolver, load_dataset
from sem_core.kinematics import KinematicModel, ModelError
from sem_ros.background import Background, repo_path
from sem_ros.params import Parameters
from sem_ros.runner import run_node
from sem_ros.status import StatusPublisher


class CalibrationNode(Node):
    def __init__(self):
        super().__init__('calibration_node')
        self.params = p = Parameters(self)
        p.declare('n_configurations', 50, 'configurations to acquire', lo=1, hi=100000)
        p.declare('nominal_model', 'config/robot_nominal.yaml', 'nominal kinematic model')
        p.declare('dataset_file', 'runs/point_link.csv', 'point-link data set (CSV j1..j6)')
        p.declare('model_file', 'runs/robot_calibrated.yaml', 'calibrated model written by '
                  'solve')
        p.declare('report_dir', 'runs/calibration_report', 'report of solve (Markdown, PNG); '
                  'empty: none')
        p.declare('folds', 5, 'k-fold validation of solve (0: none)', lo=0, hi=50)
        self.status = StatusPublisher(self, 'calibration/status')
        self.create_service(Trigger, 'calibration/solve', self._on_solve)
        self.create_service(Trigger, 'calibration/acquire', self._not_yet('acquire'))
        self.create_service(Trigger, 'calibration/validate', self._not_yet('validate'))
        self.create_service(Trigger, 'calibration/cancel', self._on_cancel)
        self.solving = Background('solve')
        self.state = 'idle'
        self.values = dict(configurations_done=0, configurations_total=p['n_configurations'],
                           rms_residual=math.nan, max_open_loop_error=math.nan,
                           model_file='')
        self.create_timer(0.5, self._tick)
        self._tick()

    def _not_yet(self, what: str):
        def refuse(request, response):
            response.success = False
            response.message = (f'calibration/{what} is not implemented yet; use '
                                'calibration/solve on a data set')
            self.get_logger().warning(response.message)
            return response
        return refuse

    def _on_solve(self, request, response):
        if self.solving.busy:
            response.success, response.message = False, 'a solve is already running'
            return response
        p = self.params
        try:
            q = load_dataset(repo_path(p['dataset_file']))
            nominal = KinematicModel.load(repo_path(p['nominal_model']))
            solver = PointLinkSolver(nominal)
        except (DatasetError, ModelError, ValueError, OSError) as exc:
            response.success, response.message = False, str(exc)
            self.get_logger().error(f'solve refused: {exc}')
            return response
        self.values['configurations_total'] = len(q)
        self.state = 'solving'
        self.solving.start(solver.solve, q, p['folds'])
        response.success = True
        response.message = f'solving {len(q)} configurations from {p["dataset_file"]}'
        self.get_logger().info(response.message)
        return response

    def _on_cancel(self, request, response):
        was = self.solving.busy
        self.solving.drop()                    # a running solve finishes unused
        self.state = 'idle'
        response.success, response.message = True, 'cancelled' if was else 'nothing to cancel'
        return response

    def _tick(self) -> None:
        done = self.solving.poll()
        if done is not None:
            self._solved(*done[1:])
        self.status.publish(self.state, 'error' if self.state.startswith('failed') else 'ok',
                            **self.values)

    def _solved(self, res, error: BaseException | None) -> None:
        p = self.params
        if error is not None:
            self.state = f'failed: {error}'
            self.get_logger().error(self.state)
            return
        out = repo_path(p['model_file'])
        out.parent.mkdir(parents=True, exist_ok=True)
        calibrated_model(res).save(out, f'Calibrated by point-link from {p["dataset_file"]}')
        if p['report_dir']:
            write_report(res, repo_path(p['report_dir']), p['dataset_file'])
        rms = float(math.sqrt((res.residuals[res.used] ** 2).mean()))
        self.values.update(configurations_done=int(res.used.sum()), rms_residual=rms,
                           model_file=str(out), identifiable=int(res.identifiable.sum()),
                           holdout=res.holdout, spread_nominal=res.nominal_spread,
                           spread=res.spread)
        for w in res.warnings:
            self.get_logger().warning(w)
        self.state = 'solved'
        self.get_logger().info(
            f'solved: {int(res.identifiable.sum())} of {len(res.names)} parameters '
            f'identifiable, TCP spread {res.nominal_spread * 1e6:.2f} -> '
            f'{res.spread * 1e6:.3f} µm, held-out {res.holdout * 1e6:.3f} µm, '
            f'{res.seconds:.2f} s -> {out}')


def main() -> int:
    return run_node(CalibrationNode)


if __name__ == '__main__':
    sys.exit(main())
