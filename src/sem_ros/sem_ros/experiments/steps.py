"""Steps shared by the experiments: status values, waiting on a status, calling a service."""

from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticStatus
from std_srvs.srv import Trigger

from sem_ros.experiments import ExperimentFailed
from sem_ros.graph import Graph, Inbox, WaitTimeout

__all__ = ['call', 'number', 'values', 'wait_state']


def values(msg: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.values}


def number(msg: DiagnosticStatus, key: str) -> float:
    try:
        return float(values(msg).get(key, 'nan'))
    except ValueError:
        return math.nan


def wait_state(inbox: Inbox, done, timeout: float, what: str, since: int,
               progress=None) -> DiagnosticStatus:
    """The first status from index ``since`` for which done(msg) holds; ``progress(msg)`` on
    every other one."""
    t_end = time.monotonic() + timeout
    i = since
    while True:
        left = t_end - time.monotonic()
        if left <= 0:
            raise ExperimentFailed(f'{what}: not within {timeout:.0f} s')
        try:
            msg = inbox.wait(timeout=min(left, 5.0), since=i, what=what)
        except WaitTimeout:
            continue
        i = inbox.messages.index(msg, i) + 1
        if done(msg):
            return msg
        if progress is not None:
            progress(msg)


def call(graph: Graph, name: str, retry_on: str = '', patience: float = 60.0) -> str:
    """Call a Trigger service; a refusal containing ``retry_on`` (a node not ready yet) is
    retried for ``patience`` seconds."""
    t_end = time.monotonic() + patience
    while True:
        res = graph.probe.call(name, Trigger, timeout=30)
        if res.success:
            return res.message
        if not retry_on or retry_on not in res.message or time.monotonic() > t_end:
            raise ExperimentFailed(f'{name} refused: {res.message}')
        time.sleep(0.5)
