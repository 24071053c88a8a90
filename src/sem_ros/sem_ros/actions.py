"""A node's long jobs as ROS 2 actions (``sem_interfaces/action/*``), one bridge for all.

Every job of this graph (an autofocus, a topography sweep, an acquisition, a solve, a
validation, a camera calibration) is a state machine that the node's own callbacks advance,
started by a Trigger service and reporting on the node's status topic. ``JobAction`` serves
such a job as an action without a second code path:

- goal: the job is started by the same entry as its service (``start``, which raises
  ``Refused`` with the reason when it cannot start, changing nothing);
- feedback: built from every status the node publishes while the job runs;
- result: built from the status that ends it, so it carries the figures the status carries,
  with ``outcome`` its message (``converged``, ``failed: <reason>``, ``cancelled``, …); a goal
  that cannot start ends at once, aborted, with ``outcome`` ``refused: <reason>``;
- cancel: the job's own cancel (which restores what the job changed), then ``canceled``.

One goal runs at a time per job; a job started by its service or ended by the node's cancel
service is seen the same way (an action goal that another cancel ended is ``aborted`` with
``outcome`` ``cancelled``).

The goal is held in the EXECUTING state without an awaiting coroutine: rclpy's Futures are
awaited by polling, and with the EventsExecutor a coroutine waiting on one kept a core busy
(2.0 s of CPU in 2.0 s, probe of this project); the result is handed to the action server
only when the job has ended.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from sem_ros.status import StatusPublisher

__all__ = ['GOAL_STATUS', 'JobAction', 'Refused', 'from_status', 'serve_trigger']

# action_msgs/msg/GoalStatus's values, as ros2 action prints them
GOAL_STATUS = {0: 'UNKNOWN', 1: 'ACCEPTED', 2: 'EXECUTING', 3: 'CANCELING', 4: 'SUCCEEDED',
               5: 'CANCELED', 6: 'ABORTED'}


class Refused(Exception):
    """A job cannot start now; the message says why (a goal's ``refused: <message>``)."""


def serve_trigger(start: Callable[[], str], response, node, what: str):
    """A job's Trigger service ``what`` over the same ``start`` as its action: ``success``
    and the start's message, or ``success`` false and ``refused: <reason>`` (logged as an
    error naming the service)."""
    try:
        response.message = start()
        response.success = True
    except Refused as exc:
        response.success, response.message = False, f'refused: {exc}'
        node.get_logger().error(f'{what}: {response.message}')
    return response


def from_status(msg_type, values: Mapping[str, Any], **renames: str):
    """A message of ``msg_type`` whose fields take the status ``values`` of the same name
    (``renames``: field = the values' key), converted to the field's type; a float that the
    values lack is NaN, other missing fields keep their defaults."""
    msg = msg_type()
    for field, kind in msg_type.get_fields_and_field_types().items():
        key = renames.get(field, field)
        if key not in values:
            if kind in ('double', 'float'):
                setattr(msg, field, math.nan)
            continue
        setattr(msg, field, _convert(values[key], kind))
    return msg


def _convert(value: Any, kind: str):
    if kind in ('double', 'float'):
        try:
            return float(value)
        except (TypeError, ValueError):
            return math.nan
    if kind.startswith(('int', 'uint')):
        try:
            return int(value)
        except (TypeError, ValueError, OverflowError):
            return 0
    if kind == 'boolean':
        return bool(value)
    if kind == 'string':
        return str(value)
    if kind.startswith('sequence<double') or kind.startswith('sequence<float'):
        items = value if isinstance(value, (list, tuple)) else \
            [v for v in str(value).split(',') if v]
        return [float(v) for v in items]
    raise TypeError(f'no conversion of {value!r} to {kind}')


class JobAction:
    """Serve one job of ``node`` as the action ``name`` of ``action_type``.

    ``start(goal)`` starts the job (publishing its running status before it returns) or raises
    ``Refused``; ``cancel()`` ends it as the node's cancel service does; ``running(message)``
    tells a status of the running job from an outcome; ``succeeded(message)`` a successful
    outcome; ``feedback(values)`` and ``result(outcome, values)`` build the messages (by
    default ``from_status`` of the status values, the result with ``outcome`` and its fields
    named as ``result_renames`` says: field = the status' key).
    """

    def __init__(self, node, action_type, name: str, status: StatusPublisher, *,
                 start: Callable[[Any], Any], cancel: Callable[[], Any],
                 running: Iterable[str] | Callable[[str], bool],
                 succeeded: Iterable[str] | Callable[[str], bool],
                 feedback: Callable[[dict], Any] | None = None,
                 result: Callable[[str, dict], Any] | None = None,
                 result_renames: Mapping[str, str] | None = None):
        self.node, self.type, self.name = node, action_type, name
        self._start, self._cancel = start, cancel
        self._running = _predicate(running)
        self._succeeded = _predicate(succeeded)
        renames = dict(result_renames or {})
        self._feedback = feedback or (lambda v: from_status(action_type.Feedback, v))
        self._result = result or (lambda o, v: from_status(action_type.Result,
                                                           {**v, 'outcome': o}, **renames))
        self.status = status
        self.goal = None                     # the goal whose job runs
        status.listeners.append(self._status)
        self.server = ActionServer(node, action_type, name, execute_callback=_unused,
                                   goal_callback=lambda request: GoalResponse.ACCEPT,
                                   handle_accepted_callback=self._accepted,
                                   cancel_callback=self._cancel_request)

    # -- the action server's callbacks (in the node's executor) --------------------------

    def _accepted(self, goal) -> None:
        _begin_execution(goal)
        if self.goal is not None:
            self._end(goal, f'refused: another {self.name} goal is running (cancel it first)',
                      {}, log=True)
            return
        self.goal = goal
        try:
            self._start(goal.request)
        except Refused as exc:
            self.goal = None
            self._end(goal, f'refused: {exc}', {}, log=True)
            return
        except Exception:
            self.goal = None
            self._end(goal, 'failed: the job did not start (see the node\'s log)', {})
            raise
        pub = self.status                   # the job may have ended at once
        self._status(pub.message, pub.level, pub.values)

    def _cancel_request(self, goal) -> CancelResponse:
        if self.goal is None or goal != self.goal:
            return CancelResponse.REJECT
        self.node.get_logger().info(f'{self.name}: goal cancelled')
        self._cancel()
        return CancelResponse.ACCEPT

    # -- the node's status ---------------------------------------------------------------

    def _status(self, message: str, level: str, values: Mapping[str, Any]) -> None:
        goal = self.goal
        if goal is None:
            return
        if self._running(message):
            if goal.is_active:
                goal.publish_feedback(self._feedback(values))
            return
        self.goal = None
        self._end(goal, message, values)

    def _end(self, goal, outcome: str, values: dict, log: bool = False) -> None:
        if log:
            self.node.get_logger().error(f'{self.name}: {outcome}')
        result = self._result(outcome, values)
        succeeded = self._succeeded(outcome)

        def finish(handle):
            # EXECUTING (or CANCELING once a cancel was accepted) to the outcome's state
            if handle.is_cancel_requested:
                handle.canceled()
            elif succeeded:
                handle.succeed()
            else:
                handle.abort()
            return result
        self.server.notify_execute(goal, finish)


def _predicate(spec) -> Callable[[str], bool]:
    if callable(spec):
        return spec
    words = frozenset(spec)
    return lambda message: message.split(':', 1)[0] in words


def _unused(goal):                     # every goal is executed through notify_execute
    raise RuntimeError('JobAction goals are not executed by the default callback')


def _begin_execution(goal) -> None:
    """ACCEPTED → EXECUTING, as ``ServerGoalHandle.execute`` does, without scheduling an
    execute callback (the result comes when the job ends)."""
    goal._update_state(_rclpy.GoalEvent.EXECUTE)
