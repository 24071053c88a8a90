"""What both viewers of the graph (the lab page, the Foxglove bridge) share: their
parameters, their lower CPU priority and the statuses they subscribe to."""

from __future__ import annotations

from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile

from sem_dashboard.view import lower_priority
from sem_ros.params import Parameters

__all__ = ['LEVELS', 'STATUS_TOPICS', 'declare_viewer', 'level_of', 'subscribe_statuses']

STATUS_TOPICS = ['/sem/status', '/robot/status', '/autofocus/status', '/visual_servo/status',
                 '/calibration/status', '/depth_control/status']
LEVELS = {0: 'ok', 1: 'warn', 2: 'error', 3: 'stale'}    # DiagnosticStatus.level (a byte)


def declare_viewer(p: Parameters, what: str, port: int, max_side: int) -> None:
    """The parameters of a viewer serving ``what`` on ``port``; its priority lowered by
    ``nice``."""
    p.declare('host', '127.0.0.1', f'address {what} is served on (localhost only by default)',
              read_only=True)
    p.declare('port', port, 'its TCP port (0: any free one, logged)', lo=0, hi=65535,
              read_only=True)
    p.declare('max_fps', 10.0, 'frames sent per second at most', lo=0.5, hi=60.0,
              read_only=True)
    p.declare('max_side', max_side, 'frames are downscaled to this longer side [px]', lo=64,
              hi=4096)
    p.declare('jpeg_quality', 85, 'JPEG quality of the frames', lo=10, hi=100)
    p.declare('nice', 10, 'CPU priority below the loops\' (added to the process\' nice value '
              'at start: the loops come first when the cores are busy)', lo=0, hi=19,
              read_only=True)
    p.declare('status_topics', STATUS_TOPICS, 'latched DiagnosticStatus topics shown',
              read_only=True)
    lower_priority(p['nice'])


def subscribe_statuses(node: Node, topics, on_status: Callable[[str, DiagnosticStatus],
                                                                None]) -> None:
    """Every status topic, latched (a viewer started late gets each node's last status)."""
    latched = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    for topic in topics:
        node.create_subscription(DiagnosticStatus, topic,
                                 lambda m, t=topic: on_status(t, m), latched)


def level_of(msg: DiagnosticStatus) -> str:
    raw = msg.level
    return LEVELS.get(raw[0] if isinstance(raw, bytes) else int(raw), 'stale')
