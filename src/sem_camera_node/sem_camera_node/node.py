"""sem_camera_node: the SEM column (skeleton: parameters and status; frames come next)."""

from __future__ import annotations

import sys

from rclpy.node import Node

from sem_ros.params import Parameters
from sem_ros.runner import run_node
from sem_ros.status import StatusPublisher


class SemCameraNode(Node):
    def __init__(self):
        super().__init__('sem_camera_node')
        p = Parameters(self)
        p.declare('backend', 'sim', 'microscope backend', choices=['sim'])
        p.declare('magnification', 8300.0, 'magnification [-]', lo=10.0, hi=1e6)
        p.declare('dwell_time', 180e-9, 'pixel dwell time [s]', lo=10e-9, hi=1e-3)
        p.declare('width', 512, 'frame width [px]', lo=16, hi=4096)
        p.declare('height', 512, 'frame height [px]', lo=16, hi=4096)
        p.declare('wd_min', 3e-3, 'lens-safety floor of the working distance [m]', lo=0.0, hi=0.1)
        p.declare('wd_max', 50e-3, 'largest working distance [m]', lo=0.0, hi=0.1)
        self.status = StatusPublisher(self, 'sem/status')
        self.create_timer(1.0, lambda: self.status.publish('idle', backend=p['backend']))


def main() -> int:
    return run_node(SemCameraNode)


if __name__ == '__main__':
    sys.exit(main())
