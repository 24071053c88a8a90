"""The one ``main()`` of every node: initialise, spin, stop cleanly on SIGINT/SIGTERM.

rclpy's own signal handlers are replaced by ours so that a node gets to run its ``shutdown()``
(halt the robot, close files) before the context goes away, and does so within a fraction of
a second of the signal.

Nodes spin in rclpy's EventsExecutor (C++, ``rclpy.experimental``): the SingleThreadedExecutor
rebuilds its wait set in Python for every callback, which at real-time factor 10 was most of
the recorder's and the calibration node's CPU (py-spy); a subscriber of 3 topics at 600
messages/s and a 20 Hz timer of simulated time took 3.51 s of CPU in 10 s with it and 0.56 s
with the EventsExecutor (``benchmarks/executor_overhead.py``).
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions

__all__ = ['StartupError', 'install_stop_handlers', 'run_node']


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
        try:
            node = factory()
        except StartupError as exc:
            name = getattr(factory, '__name__', 'node')
            print(f'[{name}] cannot start: {exc}', file=sys.stderr, flush=True)
            return 2
        executor = EventsExecutor()
        executor.add_node(node)
        try:
            while not stop.is_set() and rclpy.ok():
                executor.spin_once(timeout_sec=0.05)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        shutdown = getattr(node, 'shutdown', None)
        if shutdown is not None:
            shutdown()
        executor.shutdown(timeout_sec=1.0)
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
