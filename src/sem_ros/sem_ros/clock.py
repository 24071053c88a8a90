"""``sem_clock``: the simulation's ``/clock`` at a real-time factor.

Simulated time starts at the wall time of start-up (so bag stamps read as dates) and advances
``real_time_factor`` times faster than the steady wall clock; it is published at
``publish_rate`` Hz of wall time. Every simulated node runs with ``use_sim_time: true``.
"""

from __future__ import annotations

import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from sem_ros.conversions import to_stamp
from sem_ros.params import Parameters
from sem_ros.runner import run_node
from sem_ros.status import StatusPublisher

__all__ = ['SimClock', 'main']


class SimClock(Node):
    def __init__(self):
        super().__init__('sem_clock')
        self.params = Parameters(self)
        self.rtf = self.params.declare(
            'real_time_factor', 1.0, 'simulated seconds per wall second', lo=0.01, hi=1000.0)
        rate = self.params.declare('publish_rate', 200.0, '/clock messages per wall second',
                                   lo=1.0, hi=5000.0)
        self.params.on_change(self._changed)
        self._pub = self.create_publisher(ClockMsg, '/clock', 10)
        self._status = StatusPublisher(self, 'clock/status')
        self._sim_ns = time.time_ns()
        self._wall = time.monotonic_ns()
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / rate, self._tick, clock=wall)
        self.create_timer(1.0, self._report, clock=wall)

    def now_ns(self) -> int:
        wall = time.monotonic_ns()
        return self._sim_ns + int((wall - self._wall) * self.rtf)

    def _changed(self, changed: dict) -> None:
        if 'real_time_factor' in changed:
            # Re-anchor so that simulated time stays continuous across the change.
            self._sim_ns, self._wall = self.now_ns(), time.monotonic_ns()
            self.rtf = float(changed['real_time_factor'])
            self.get_logger().info(f'real_time_factor now {self.rtf}')

    def _tick(self) -> None:
        self._pub.publish(ClockMsg(clock=to_stamp(self.now_ns())))

    def _report(self) -> None:
        self._status.publish('running', real_time_factor=self.rtf,
                             sim_time=self.now_ns() * 1e-9)


def main() -> int:
    return run_node(SimClock)


if __name__ == '__main__':
    sys.exit(main())
