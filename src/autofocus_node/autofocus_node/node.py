"""autofocus_node: focus laws and depth from focus (skeleton: parameters and status)."""

from __future__ import annotations

import sys

from rclpy.node import Node

from sem_ros.params import Parameters
from sem_ros.runner import run_node
from sem_ros.status import StatusPublisher


class AutofocusNode(Node):
    def __init__(self):
        super().__init__('autofocus_node')
        p = Parameters(self)
        p.declare('method', 'servo', 'focus law', choices=['servo', 'adam', 'search'])
        p.declare('sharpness', 'normalized_variance', 'focus measure',
                  choices=['normalized_variance'])
        self.status = StatusPublisher(self, 'autofocus/status')
        self.create_timer(1.0, lambda: self.status.publish('idle', method=p['method']))


def main() -> int:
    return run_node(AutofocusNode)


if __name__ == '__main__':
    sys.exit(main())
