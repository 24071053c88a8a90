"""Run a graph of node processes and observe it over ROS: used by experiments and tests.

``Graph`` starts nodes through ``scripts/run_node.sh`` (the one way to start a node) in their
own process groups, on a ROS_DOMAIN_ID reserved for this run and with localhost discovery, and
stops every one of them when it is closed. ``GraphProbe`` is an rclpy node spinning in a
background thread of the calling process, with helpers that wait for a topic, a message, a
service or a status instead of sleeping fixed times.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from sem_core.domain import reserve_domain_id
from sem_core.paths import find_root
from sem_core.processes import ManagedProcess, ProcessGroup, StopResult
from sem_ros.actions import GOAL_STATUS

__all__ = ['GoalRun', 'Graph', 'GraphProbe', 'Inbox', 'WaitTimeout', 'graph_env']


class WaitTimeout(AssertionError):
    """What was waited for did not happen in time (an AssertionError, for pytest)."""


def graph_env(domain_id: int, base: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ if base is None else base)
    env.update({
        'ROS_DOMAIN_ID': str(domain_id),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'),
        'PYTHONUNBUFFERED': '1',
        'RCUTILS_COLORIZED_OUTPUT': '0',
        'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
    })
    return env


class Inbox:
    """Messages received on one subscription, with their reception times.

    ``times``: time.monotonic() when the callback ran; ``received_ns``: the middleware's own
    reception stamp (system time, ns), free of the executor's scheduling delays;
    ``source_ns``: the publisher's stamp of when it wrote the message (system time, ns).
    """

    def __init__(self):
        self.messages: list[Any] = []
        self.times: list[float] = []
        self.received_ns: list[int] = []
        self.source_ns: list[int] = []
        self._cond = threading.Condition()

    def _put(self, msg: Any, info: dict) -> None:
        with self._cond:
            self.messages.append(msg)
            self.times.append(time.monotonic())
            self.received_ns.append(int(info.get('received_timestamp', 0)))
            self.source_ns.append(int(info.get('source_timestamp', 0)))
            self._cond.notify_all()

    def __len__(self) -> int:
        return len(self.messages)

    @property
    def last(self) -> Any:
        return self.messages[-1] if self.messages else None

    def wait(self, predicate: Callable[[Any], bool] = lambda m: True, timeout: float = 10.0,
             what: str = 'a message', since: int = 0) -> Any:
        """First message (index >= ``since``) satisfying ``predicate``; WaitTimeout if none."""
        t_end = time.monotonic() + timeout
        i = since
        with self._cond:
            while True:
                while i < len(self.messages):
                    if predicate(self.messages[i]):
                        return self.messages[i]
                    i += 1
                left = t_end - time.monotonic()
                if left <= 0:
                    raise WaitTimeout(f'no {what} within {timeout:.1f} s '
                                      f'({len(self.messages)} messages seen)')
                self._cond.wait(left)

    def wait_count(self, count: int, timeout: float = 10.0) -> None:
        t_end = time.monotonic() + timeout
        with self._cond:
            while len(self.messages) < count:
                left = t_end - time.monotonic()
                if left <= 0:
                    raise WaitTimeout(f'{len(self.messages)} of {count} messages '
                                      f'within {timeout:.1f} s')
                self._cond.wait(left)


def _wait_future(future, timeout: float, what: str):
    t_end = time.monotonic() + timeout
    while not future.done():
        if time.monotonic() > t_end:
            raise WaitTimeout(f'{what} within {timeout:.1f} s')
        time.sleep(0.005)
    return future.result()


class GoalRun:
    """A goal sent by ``GraphProbe.send_goal``: its feedback as it comes, its result."""

    def __init__(self, name: str, lock: threading.Lock):
        self.name = name
        self._lock = lock                  # the probe's: its executor spins in another thread
        self.handle = None
        self.feedback: list[Any] = []

    def _feedback(self, msg) -> None:
        self.feedback.append(msg.feedback)

    @property
    def accepted(self) -> bool:
        return bool(self.handle is not None and self.handle.accepted)

    def wait_feedback(self, count: int, timeout: float = 30.0) -> None:
        t_end = time.monotonic() + timeout
        while len(self.feedback) < count:
            if time.monotonic() > t_end:
                raise WaitTimeout(f'action {self.name}: {len(self.feedback)} of {count} '
                                  f'feedback messages within {timeout:.1f} s')
            time.sleep(0.01)

    def cancel(self, timeout: float = 10.0):
        """Request the cancel; the cancel response."""
        with self._lock:
            future = self.handle.cancel_goal_async()
        return _wait_future(future, timeout,
                            f'action {self.name}: no answer to the cancel')

    def result(self, timeout: float = 60.0) -> tuple[str, Any]:
        """(final status word, result message) once the goal has ended."""
        with self._lock:
            future = self.handle.get_result_async()
        res = _wait_future(future, timeout,
                           f'action {self.name}: no result')
        return GOAL_STATUS.get(res.status, str(res.status)), res.result


class GraphProbe:
    """An rclpy node in its own context, spun in a background thread."""

    def __init__(self, domain_id: int, name: str = 'sem_probe'):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(name, context=self.context)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._lock = threading.Lock()
        self._pubs: dict[str, Any] = {}
        self._actions: dict[str, Any] = {}
        self.errors: list[str] = []
        self._running = True
        self._thread = threading.Thread(target=self._spin, name=f'{name}-spin', daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        # Entities are created under the same lock: rclpy's executor must not rebuild its wait
        # set while another thread adds a subscription or client to the node.
        while self._running and self.context.ok():
            with self._lock:
                try:
                    self._executor.spin_once(timeout_sec=0.01)
                except Exception as exc:
                    if not self._running:
                        return
                    self.errors.append(repr(exc))
            time.sleep(0)

    def subscribe(self, topic: str, msg_type, qos: QoSProfile | int | None = None,
                  latched: bool = False, raw: bool = False) -> Inbox:
        """Collect messages of ``topic``; ``raw``: keep the CDR bytes (no deserialisation)."""
        inbox = Inbox()
        if qos is None:
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                             else DurabilityPolicy.VOLATILE)
        with self._lock:
            self.node.create_subscription(msg_type, topic, inbox._put, qos, raw=raw)
        return inbox

    def publisher(self, topic: str, msg_type, qos: QoSProfile | int = 10,
                  match_timeout: float = 5.0):
        """The probe's publisher of ``topic``; a new one is returned once it has matched
        every subscription the graph already knows of (up to ``match_timeout`` s). That is
        this side of the match only: the subscriber's side matches the new publisher when
        discovery reaches its process, and a message published before is lost (a trajectory
        sent right after creating the publisher never arrived, twice in a suite). Create
        publishers early, or check the command's effect and send it again
        (``experiments.steps.ramp_joints`` does)."""
        with self._lock:
            pub = self._pubs.get(topic)
            new = pub is None
            if new:
                pub = self._pubs[topic] = self.node.create_publisher(msg_type, topic, qos)
        t_end = time.monotonic() + match_timeout
        while new and time.monotonic() < t_end and \
                pub.get_subscription_count() < self.node.count_subscribers(topic):
            time.sleep(0.01)
        return pub

    def publish(self, topic: str, msg) -> None:
        self.publisher(topic, type(msg)).publish(msg)

    def wait_for_topic(self, topic: str, timeout: float = 10.0, publishers: int = 1) -> None:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if self.node.count_publishers(topic) >= publishers:
                return
            time.sleep(0.05)
        raise WaitTimeout(f'topic {topic} has no publisher within {timeout:.1f} s')

    def wait_for_subscriber(self, topic: str, timeout: float = 10.0) -> None:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if self.node.count_subscribers(topic) >= 1:
                return
            time.sleep(0.05)
        raise WaitTimeout(f'topic {topic} has no subscriber within {timeout:.1f} s')

    def client(self, name: str, srv_type, timeout: float = 10.0):
        with self._lock:
            client = self.node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise WaitTimeout(f'service {name} not available within {timeout:.1f} s')
        return client

    def call(self, name: str, srv_type, request=None, timeout: float = 10.0):
        client = self.client(name, srv_type, timeout)
        future = client.call_async(request if request is not None else srv_type.Request())
        return _wait_future(future, timeout, f'service {name} did not answer')

    def send_goal(self, name: str, action_type, goal=None, timeout: float = 10.0) -> GoalRun:
        """Send a goal to the action ``name`` and return it once accepted (or rejected)."""
        from rclpy.action import ActionClient
        with self._lock:
            client = self._actions.get(name)
            if client is None:
                client = self._actions[name] = ActionClient(self.node, action_type, name)
        if not client.wait_for_server(timeout_sec=timeout):
            raise WaitTimeout(f'action {name} not available within {timeout:.1f} s')
        run = GoalRun(name, self._lock)
        with self._lock:
            sent = client.send_goal_async(goal if goal is not None else action_type.Goal(),
                                          feedback_callback=run._feedback)
        run.handle = _wait_future(sent, timeout, f'action {name}: no answer to the goal')
        return run

    def set_parameters(self, node: str, timeout: float = 10.0, **values):
        """Set parameters of ``node`` (its fully qualified name); returns the results."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        request = SetParameters.Request()
        request.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self.call(f'{node}/set_parameters', SetParameters, request, timeout).results

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        self._executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class Graph:
    """Node processes of one run, plus a probe, on one reserved domain."""

    def __init__(self, log_dir: str | os.PathLike, domain_id: int | None = None,
                 root: Path | None = None, probe: bool = True):
        self.root = root or find_root()
        self.domain_id = domain_id if domain_id is not None else reserve_domain_id()
        self.env = graph_env(self.domain_id)
        self.env['SEM_ROOT'] = str(self.root)
        self.processes = ProcessGroup(log_dir, self.env, cwd=self.root)
        self.probe = GraphProbe(self.domain_id) if probe else None

    def start_node(self, package: str, *ros_args: str, name: str | None = None,
                   env: dict[str, str] | None = None) -> ManagedProcess:
        argv = [str(self.root / 'scripts' / 'run_node.sh'), package, *ros_args]
        return self.processes.start(name or package, argv, env)

    def start_script(self, script: str, *args: str, name: str | None = None) -> ManagedProcess:
        argv = [str(self.root / 'scripts' / script), *args]
        return self.processes.start(name or Path(script).stem, argv)

    def logs(self) -> dict[str, str]:
        return {p.log_path.name: p.log_text() for p in self.processes.processes}

    def close(self) -> dict[str, StopResult]:
        results = self.processes.stop_all()
        if self.probe is not None:
            self.probe.close()
            self.probe = None
        return results

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
