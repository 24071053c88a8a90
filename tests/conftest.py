"""Graph-test harness: fixtures that start real node processes and observe them over ROS.

- One ROS_DOMAIN_ID is reserved per test session (a file lock, so parallel sessions on this
  machine never share one) and discovery stays on localhost. Both are set in os.environ before
  anything initialises rclpy, and passed to every process the tests start.
- ``graph`` starts nodes through scripts/run_node.sh, each in its own process group, and stops
  every one of them after the test, pass or fail; a SIGTERM to pytest becomes an interrupt so
  that the same clean-up runs (and sem_core.processes stops leftovers at exit).
- When a test fails, the log of every process it started is attached to the report.
- Every test that starts nodes carries the ``graph`` marker (``-m 'not graph'`` runs the
  ROS-free suite alone): a test that uses the ``graph`` fixture without it is refused at
  collection.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from sem_core.domain import reserve_domain_id  # noqa: E402

DOMAIN_ID = reserve_domain_id()
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ['SEM_ROOT'] = str(ROOT)


def _sigterm(signum, frame):
    raise KeyboardInterrupt('SIGTERM')


signal.signal(signal.SIGTERM, _sigterm)


def pytest_report_header(config):
    return (f'ROS_DOMAIN_ID={DOMAIN_ID} '
            f'ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}')


def pytest_collection_modifyitems(config, items):
    unmarked = [item.nodeid for item in items
                if 'graph' in getattr(item, 'fixturenames', ()) and
                item.get_closest_marker('graph') is None]
    if unmarked:
        raise pytest.UsageError('tests that start nodes (the graph fixture) without the '
                                f'graph marker: {", ".join(unmarked)}')


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    graph = getattr(item, '_sem_graph', None)
    if graph is not None and report.failed:
        for name, text in graph.logs().items():
            report.sections.append((f'process log {name}', text[-20000:] or '(empty)'))


@pytest.fixture
def graph(request, tmp_path):
    """A Graph on the session's domain; every process it starts is stopped afterwards."""
    from sem_ros.graph import Graph

    g = Graph(tmp_path / 'logs', domain_id=DOMAIN_ID, root=ROOT)
    request.node._sem_graph = g
    try:
        yield g
    finally:
        g.close()


@pytest.fixture
def venv_python() -> str:
    return str(ROOT / '.venv' / 'bin' / 'python')
