"""target_trajectory: publishes a moving ``visual_servo/target`` (the IBVS paper's tasks).

Shapes ``step``, ``square``, ``circle``, ``sinusoid`` (``trajectories.target_at``) of
``size`` pixels around ``centre`` [px], one lap per ``period`` seconds, at ``rate`` Hz, for
``laps`` laps (0: until stopped), after ``delay`` seconds.
"""

from __future__ import annotations

import sys

from geometry_msgs.msg import PointStamped
from rclpy.node import Node

from sem_ros.params import Parameters
from sem_ros.runner import run_node
from visual_servo_node.trajectories import SHAPES, target_at


class TargetTrajectoryNode(Node):
    def __init__(self):
        super().__init__('target_trajectory')
        self.params = p = Parameters(self)
        p.declare('shape', 'circle', 'trajectory shape', choices=list(SHAPES))
        p.declare('centre', [319.5, 239.5], 'centre of the shape in the image [px]')
        p.declare('size', 100.0, 'size of the shape [px] (square side, circle diameter, step '
                  'length)', lo=0.0, hi=1e5)
        p.declare('period', 10.0, 'time per lap [s]', lo=0.01, hi=1e5)
        p.declare('rate', 33.0, 'publication rate [1/s]', lo=0.1, hi=1000.0, read_only=True)
        p.declare('laps', 0.0, 'laps before it stops publishing (0: forever)', lo=0.0, hi=1e6)
        p.declare('delay', 0.0, 'wait before the first lap [s]', lo=0.0, hi=1e5)
        p.declare('frame_id', 'sem_image', 'header.frame_id')
        self.pub = self.create_publisher(PointStamped, 'visual_servo/target', 10)
        self.t0 = self.get_clock().now().nanoseconds * 1e-9 + p['delay']
        self.create_timer(1.0 / p['rate'], self._tick)
        self.get_logger().info(f'{p["shape"]} of {p["size"]:.1f} px around '
                               f'({p["centre"][0]:.1f}, {p["centre"][1]:.1f}) px, '
                               f'{p["period"]:.2f} s per lap')

    def _tick(self) -> None:
        p = self.params
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9 - self.t0
        if t < 0 or (p['laps'] > 0 and t > p['laps'] * p['period']):
            return
        x, y = target_at(p['shape'], t, tuple(p['centre']), p['size'], p['period'])
        msg = PointStamped()
        msg.header.stamp = now.to_msg()
        msg.header.frame_id = p['frame_id']
        msg.point.x, msg.point.y = float(x), float(y)
        self.pub.publish(msg)


def main() -> int:
    return run_node(TargetTrajectoryNode)


if __name__ == '__main__':
    sys.exit(main())
