"""calibration_node: point-link calibration (skeleton: parameters and status)."""

from __future__ import annotations

import sys

from rclpy.node import Node

from sem_ros.params import Parameters
from sem_ros.runner import run_node
from sem_ros.status import StatusPublisher


class CalibrationNode(Node):
    def __init__(self):
        super().__init__('calibration_node')
        p = Parameters(self)
        p.declare('n_configurations', 50, 'configurations to acquire', lo=1, hi=100000)
        self.status = StatusPublisher(self, 'calibration/status')
        self.create_timer(1.0, lambda: self.status.publish(
            'idle', configurations_done=0, configurations_total=p['n_configurations']))


def main() -> int:
    return run_node(CalibrationNode)


if __name__ == '__main__':
    sys.exit(main())
