"""robot_driver_node: the 3P3R micro-robot driver (skeleton: parameters and status)."""

from __future__ import annotations

import sys

from rclpy.node import Node

from sem_ros.params import Parameters
from sem_ros.runner import run_node
from sem_ros.status import StatusPublisher


class RobotDriverNode(Node):
    def __init__(self):
        super().__init__('robot_driver_node')
        p = Parameters(self)
        p.declare('backend', 'sim', 'robot backend', choices=['sim'])
        p.declare('command_timeout', 0.2, 'velocity watchdog [s]', lo=0.01, hi=10.0)
        self.status = StatusPublisher(self, 'robot/status')
        self.create_timer(1.0, lambda: self.status.publish('idle', backend=p['backend']))


def main() -> int:
    return run_node(RobotDriverNode)


if __name__ == '__main__':
    sys.exit(main())
