"""``/<namespace>/status`` as diagnostic_msgs/DiagnosticStatus, one publisher per node."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile

__all__ = ['StatusPublisher']

LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
          'error': DiagnosticStatus.ERROR, 'stale': DiagnosticStatus.STALE}


class StatusPublisher:
    """Publishes the node's state (``message``) and key figures (``values``)."""

    def __init__(self, node: Node, topic: str, hardware_id: str = '', name: str | None = None):
        # Transient local, depth 1: a late subscriber (a client, a test, a recorder) gets the
        # last status at once, and nodes keep a job's outcome as the message until the next
        # job, so the last status says how the last job ended.
        qos = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        self._pub = node.create_publisher(DiagnosticStatus, topic, qos)
        # ``name``: the node the status is of, when another node publishes it for that one
        # (the robot driver's writer process)
        self._name = name or node.get_fully_qualified_name()
        self._hardware_id = hardware_id
        self.message = 'idle'
        self.level = 'ok'
        self.values: dict[str, Any] = {}
        # called with (message, level, values) after every publish (sem_ros.actions); the
        # values are this publisher's own, to be read, not kept or changed
        self.listeners: list[Callable[[str, str, dict[str, Any]], None]] = []

    def publish(self, message: str | None = None, level: str | None = None,
                **values: Any) -> None:
        if message is not None:
            self.message = message
        if level is not None:
            self.level = level
        self.values.update(values)
        msg = DiagnosticStatus(level=LEVELS[self.level], name=self._name,
                               message=self.message, hardware_id=self._hardware_id)
        msg.values = [KeyValue(key=k, value=_fmt(v)) for k, v in self.values.items()]
        self._pub.publish(msg)
        for listener in self.listeners:
            listener(self.message, self.level, self.values)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return repr(float(value))          # a numpy float's repr is 'np.float64(…)'
    if isinstance(value, (list, tuple)):
        return ','.join(_fmt(v) for v in value)
    return str(value)
