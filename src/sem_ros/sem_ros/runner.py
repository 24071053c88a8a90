"""The one ``main()`` of every node: initialise, spin, stop cleanly on SIGINT/SIGTERM.

rclpy's own signal handlers are replaced by ours so that a node gets to run its ``shutdown()``
(halt the robot, close files) before the context goes away, and does so within a fraction of
a second of the signal.

Nodes spin in rclpy's EventsExecutor (C++, ``rclpy.experimental``): the SingleThreadedExecutor
rebuilds its wait set in Python for every callback, which at real-time factor 10 was most of
the recorder's and the calibration node's CPU (py-spy); a subscriber of 3 topics at 600
messages/s and a 20 Hz timer of simulated time took 3.51 s of CPU in 10 s with it and 0.56 s
with the EventsExecutor (``benchmarks/executor_overhead.py``).

That executor re-raises an exception from a callback out of ``spin_once``. A node's
callbacks refuse bad input themselves; one that raises anyway (a case nobody foresaw) must
not take the node down with it, skipping its shutdown: the exception is logged as an error
with its traceback, and the node spins on (the executor stays usable, and the message that
caused it changes nothing more than the callback had done when it raised).
"""

from __future__ import annotations

import signal
import sys
import threading
import traceback
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions

from sem_ros.log import RateLimitedLog

__all__ = ['SideExecutor', 'StartupError', 'install_stop_handlers', 'run_node']


class StartupError(Exception):
    """A node cannot start with its parameters; the message is one line for the user."""


def install_stop_handlers() -> threading.Event:
    """SIGINT and SIGTERM set the returned event instead of raising."""
    stop = threading.Event()

    def _handler(signum, frame):
        stop.set()

    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)
    return stop


def run_node(factory: Callable[[], rclpy.node.Node], args: list[str] | None = None) -> int:
    """Create the node with ``factory`` and spin it until a stop signal; returns the exit code.

    A node that needs work done after the signal defines ``shutdown()``; it is called while
    the context is still valid, so it may still publish (e.g. a zero-velocity command).
    """
    stop = install_stop_handlers()
    rclpy.init(args=sys.argv if args is None else args,
               signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        from sem_ros.params import check_overrides  # (params imports StartupError)
        try:
            node = factory()
            check_overrides(node)
        except StartupError as exc:
            name = getattr(factory, '__name__', 'node')
            print(f'[{name}] cannot start: {exc}', file=sys.stderr, flush=True)
            shutdown = getattr(node, 'shutdown', None)
            if shutdown is not None:
                shutdown()
            return 2
        executor = EventsExecutor()
        executor.add_node(node)
        _spin(executor, node, stop)
        shutdown = getattr(node, 'shutdown', None)
        if shutdown is not None:
            shutdown()
        executor.shutdown(timeout_sec=1.0)
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def _spin(executor, node, stop: threading.Event) -> None:
    failures = RateLimitedLog(node.get_logger().error, 1.0, count_quiet=True)
    while not stop.is_set() and rclpy.ok(context=node.context):
        try:
            executor.spin_once(timeout_sec=0.05)
        except (KeyboardInterrupt, ExternalShutdownException):
            break
        except Exception as exc:        # a callback raised: log it, keep the node up
            _log_failure(failures, exc)


class SideExecutor:
    """Spin a second node of the process in a thread of its own, with ``run_node``'s rules.

    For what no input may delay: the robot's control loop and its stop service run on one,
    so that a callback of the main node that takes long (a large trajectory checked, a flood
    of commands) never holds them up. ``close()`` ends the thread and destroys the node.
    """

    def __init__(self, node, name: str):
        self.node = node
        self._stop = threading.Event()
        self._executor = EventsExecutor(context=node.context)
        self._executor.add_node(node)
        self._thread = threading.Thread(target=_spin, args=(self._executor, node, self._stop),
                                        name=name, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


def _log_failure(log: RateLimitedLog, exc: Exception) -> None:
    """An error with the traceback's last frames; the same place at most once a second."""
    where = ''.join(traceback.format_exception(exc)[-3:]).rstrip()
    log(where, f'a callback raised {type(exc).__name__}: {exc} (the node keeps running)\n'
               f'{where}')
