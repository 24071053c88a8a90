"""visual_servo_node: visual servoing of the robot (skeleton: parameters and status)."""

from __future__ import annotations

import sys

from rclpy.node import Node

from sem_ros.params import Parameters
from sem_ros.runner import run_node
from sem_ros.status import StatusPublisher


class VisualServoNode(Node):
    def __init__(self):
        super().__init__('visual_servo_node')
        p = Parameters(self)
        p.declare('mode', 'center_homography', 'servo scheme',
                  choices=['center_homography', 'ibvs_calibrated', 'ibvs_uncalibrated',
                           'pbvs_stereo'])
        p.declare('gain', 0.5, 'proportional gain lambda [1/s]', lo=0.0, hi=100.0)
        self.status = StatusPublisher(self, 'visual_servo/status')
        self.create_timer(1.0, lambda: self.status.publish('idle', mode=p['mode']))


def main() -> int:
    return run_node(VisualServoNode)


if __name__ == '__main__':
    sys.exit(main())
