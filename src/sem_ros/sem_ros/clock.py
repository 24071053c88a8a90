"""``sem_clock``: the simulation's ``/clock`` at a real-time factor, paced by its consumers.

Simulated time starts at the wall time of start-up (so bag stamps read as dates) and advances
``real_time_factor`` times faster than the steady wall clock; it is published at
``publish_rate`` Hz of wall time. Every simulated node runs with ``use_sim_time: true``.

Pacing (``sem_core.pacing.PacedClock``): the header stamps of the ``pace_topics`` (by
default the camera's frames, the tracked object and the robot's joint states: the simulated
column, the loop and the simulated robot) hold simulated time back while they are
more than ``max_lag`` behind it, so that a machine that cannot keep up slows the simulation
down instead of starving its control loops; a topic silent for ``max_hold`` wall seconds
holds nothing. ``clock/status`` reports the wall time held, the real-time factor reached and
the pace topics that hold it now (``pacing_on``: those heard from within ``max_hold``).
"""

from __future__ import annotations

import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from sem_core.pacing import PacedClock
from sem_ros.conversions import message_type, to_stamp
from sem_ros.params import Parameters
from sem_ros.runner import run_node
from sem_ros.status import StatusPublisher

__all__ = ['SimClock', 'header_stamp_ns', 'main']


def header_stamp_ns(data: bytes) -> int | None:
    """The header stamp [ns] of a serialised message whose first field is a std_msgs/Header
    (CDR: 4 bytes of encapsulation, then int32 sec and uint32 nanosec); None if too short."""
    if len(data) < 12:
        return None
    order = 'little' if data[1] & 1 else 'big'
    sec = int.from_bytes(data[4:8], order, signed=True)
    nsec = int.from_bytes(data[8:12], order)
    return sec * 1_000_000_000 + nsec


class SimClock(Node):
    def __init__(self):
        super().__init__('sem_clock')
        self.params = p = Parameters(self)
        rtf = p.declare('real_time_factor', 1.0, 'simulated seconds per wall second',
                        lo=0.01, hi=1000.0)
        rate = p.declare('publish_rate', 200.0, '/clock messages per wall second',
                         lo=1.0, hi=5000.0)
        p.declare('pace_topics', ['/sem/state', '/visual_servo/object', '/joint_states'],
                  'header-stamped '
                  'topics whose stamps hold simulated time back (none: [\'\'])',
                  read_only=True)
        max_lag = p.declare('max_lag', 2.0, 'simulated time runs at most this far ahead of '
                            'the last stamp of a pace topic [s]', lo=0.0, hi=3600.0,
                            read_only=True)
        max_hold = p.declare('max_hold', 2.0, 'a pace topic silent for this long holds '
                             'nothing [s of wall time]', lo=0.0, hi=3600.0, read_only=True)
        p.on_change(self._changed)
        self._pub = self.create_publisher(ClockMsg, '/clock', 10)
        self._status = StatusPublisher(self, 'clock/status')
        self.paced = PacedClock(time.time_ns(), time.monotonic_ns(), rtf, max_lag, max_hold)
        self._pace = [t for t in p['pace_topics'] if t]
        self._subs: dict[str, object] = {}
        self._last_report = (time.monotonic_ns(), self.paced.last_ns)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / rate, self._tick, clock=wall)
        self.create_timer(1.0, self._report, clock=wall)

    @property
    def rtf(self) -> float:
        return self.paced.rtf

    def now_ns(self) -> int:
        return self.paced.now(time.monotonic_ns())

    def _changed(self, changed: dict) -> None:
        if 'real_time_factor' in changed:
            self.paced.set_rate(float(changed['real_time_factor']), time.monotonic_ns())
            self.get_logger().info(f'real_time_factor now {self.rtf}')

    def _discover(self) -> None:
        """Subscribe to the pace topics as they appear (raw: only the stamp is read)."""
        if len(self._subs) == len(self._pace):
            return
        types = dict(self.get_topic_names_and_types())
        for topic in self._pace:
            if topic in self._subs or topic not in types:
                continue
            self._subs[topic] = None
            try:
                cls = message_type(types[topic][0])
                first = next(iter(cls.get_fields_and_field_types().items()), ('', ''))
            except (ImportError, AttributeError, ValueError):
                cls, first = None, ('', '')
            if first != ('header', 'std_msgs/Header'):
                self.get_logger().error(f'pace topic {topic} [{types[topic][0]}] has no '
                                        'header stamp: not pacing on it')
                continue
            qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, topic=topic: self._mark(topic, data), qos, raw=True)
            self.get_logger().info(f'pacing on {topic}')

    def _mark(self, topic: str, data: bytes) -> None:
        stamp = header_stamp_ns(data)
        if stamp is not None:
            self.paced.mark(topic, stamp, time.monotonic_ns())

    def _tick(self) -> None:
        self._pub.publish(ClockMsg(clock=to_stamp(self.now_ns())))

    def _report(self) -> None:
        self._discover()
        wall, sim = time.monotonic_ns(), self.now_ns()
        w0, s0 = self._last_report
        self._last_report = (wall, sim)
        reached = (sim - s0) / (wall - w0) if wall > w0 else 0.0
        self._status.publish('held' if self.paced.holder else 'running',
                             real_time_factor=self.rtf, reached_rtf=round(reached, 3),
                             held_s=round(self.paced.held(wall), 3),
                             held_by=self.paced.holder, sim_time=sim * 1e-9,
                             pacing_on=','.join(self.paced.live(wall)))


def main() -> int:
    return run_node(SimClock)


if __name__ == '__main__':
    sys.exit(main())
