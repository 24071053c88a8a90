"""The robot driver's own velocity limits, asked over its parameter service: a node that
commands the robot keeps its commands within them (the driver refuses, and so stops at, a
command beyond its limit).

``RobotLimits`` asks ``<robot_node>/get_parameters`` for ``max_velocity`` once a second until
the driver answers six finite values ≥ 0, then stops asking; ``vmax`` is None until then.
``clamp(limit)`` is the smaller of a node's own limits and the robot's; ``over(value)`` says
which of a node's limits is above the robot's (for a parameter validator).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient

__all__ = ['RobotLimits']


class RobotLimits:
    def __init__(self, node: Node, robot_node: str, warn: Callable[[str, str], None],
                 known: Callable[[np.ndarray], None] | None = None):
        self._client = AsyncParameterClient(node, robot_node)
        self._warn, self._known = warn, known
        self._pending = None
        self.vmax: np.ndarray | None = None
        self._timer = node.create_timer(1.0, self._ask)

    def _ask(self) -> None:
        if self.vmax is not None or self._pending is not None:
            return
        if not self._client.services_are_ready():
            return
        self._pending = self._client.get_parameters(['max_velocity'])
        self._pending.add_done_callback(self._answered)

    def _answered(self, future) -> None:
        self._pending = None
        try:
            values = list(future.result().values[0].double_array_value)
        except Exception as exc:        # no answer, or no such parameter: asked again
            self._warn('robot_limits', f'the robot\'s max_velocity is not known yet: {exc}')
            return
        if len(values) != 6 or not all(math.isfinite(v) and v >= 0 for v in values):
            self._warn('robot_limits', f'the robot answered max_velocity {values}: ignored')
            return
        self.vmax = np.array(values)
        self._timer.cancel()
        if self._known is not None:
            self._known(self.vmax)

    def clamp(self, limit) -> np.ndarray:
        own = np.asarray(limit, dtype=float)
        return own if self.vmax is None else np.minimum(own, self.vmax)

    def over(self, value) -> str | None:
        """Why ``value`` (six limits) is above the robot's own, or None."""
        if self.vmax is not None and len(value) == 6:
            over = [i for i in range(6) if value[i] > self.vmax[i]]
            if over:
                i = over[0]
                return (f'index {i} (j{i + 1}) {value[i]!r} is above the robot\'s own '
                        f'limit {float(self.vmax[i])!r}')
        return None
