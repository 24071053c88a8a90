"""CPU that an action server spends while its goal's job runs, in rclpy's EventsExecutor.

A job of this graph lasts seconds to minutes and is advanced by the node's own callbacks; the
action server only has to wait for its outcome. Two ways to wait are measured in one process,
on one job (a timer that ends it after ``--seconds``, with feedback every 0.1 s):

- ``await``: the execute callback is a coroutine that awaits an rclpy Future set when the job
  ends (the usual rclpy pattern);
- ``JobAction``: ``sem_ros.actions.JobAction``, which holds the goal without a coroutine and
  hands the result to the server when the job's status says it ended.

Prints the process CPU time during each wait and its ratio to the wall time.

    .venv/bin/python benchmarks/action_wait_cpu.py [--seconds 2]
"""

from __future__ import annotations

import argparse
import os
import threading
import time

import rclpy
from rclpy.action import ActionClient, ActionServer
from rclpy.experimental import EventsExecutor
from rclpy.task import Future

from sem_core.domain import reserve_domain_id
from sem_interfaces.action import Autofocus
from sem_ros.actions import JobAction, Refused
from sem_ros.status import StatusPublisher


class Job:
    """A job that runs ``seconds`` and reports every 0.1 s on a status publisher."""

    def __init__(self, node, seconds: float):
        self.node, self.seconds = node, seconds
        self.status = StatusPublisher(node, 'bench/status')
        self.t_end: float | None = None
        self.done: Future | None = None
        node.create_timer(0.1, self._tick)

    def start(self) -> None:
        if self.t_end is not None:
            raise Refused('running')
        self.t_end = time.monotonic() + self.seconds
        self.status.publish('running', frames=0)

    def _tick(self) -> None:
        if self.t_end is None:
            return
        if time.monotonic() < self.t_end:
            self.status.publish('running', frames=self.status.values['frames'] + 1)
            return
        self.t_end = None
        self.status.publish('converged')
        if self.done is not None:
            self.done.set_result('converged')
            self.done = None


def measure(way: str, seconds: float) -> tuple[float, float]:
    node = rclpy.create_node(f'bench_{way}')
    job = Job(node, seconds)
    name = f'bench/{way}'
    if way == 'await':
        async def execute(goal):
            job.done = Future()
            job.start()
            outcome = await job.done
            goal.succeed()
            return Autofocus.Result(outcome=outcome)
        server = ActionServer(node, Autofocus, name, execute)
    else:
        server = JobAction(node, Autofocus, name, job.status, start=lambda goal: job.start(),
                           cancel=lambda: None, running=('running',),
                           succeeded=('converged',))
    client_node = rclpy.create_node(f'bench_client_{way}')
    client = ActionClient(client_node, Autofocus, name)
    executor = EventsExecutor()
    executor.add_node(node)
    executor.add_node(client_node)
    times: dict[str, float] = {}

    def drive():
        client.wait_for_server(timeout_sec=10)
        sent = client.send_goal_async(Autofocus.Goal())
        while not sent.done():
            time.sleep(0.01)
        result = sent.result().get_result_async()
        t0, c0 = time.monotonic(), time.process_time()
        while not result.done():
            time.sleep(0.01)
        times['wall'], times['cpu'] = time.monotonic() - t0, time.process_time() - c0
    thread = threading.Thread(target=drive, daemon=True)
    thread.start()
    t_end = time.monotonic() + seconds + 20
    while thread.is_alive() and time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.05)
    executor.shutdown(timeout_sec=1.0)
    del server
    node.destroy_node()
    client_node.destroy_node()
    return times['wall'], times['cpu']


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=2.0, help='how long the job runs [s]')
    a = ap.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init(domain_id=reserve_domain_id())
    try:
        rows = {way: measure(way, a.seconds) for way in ('await', 'JobAction')}
    finally:
        rclpy.try_shutdown()
    base = rows['await'][1]
    for way, (wall, cpu) in rows.items():
        print(f'{way:10s} wait {wall:5.2f} s, process CPU {cpu:5.2f} s ({cpu / wall:4.0%} of a '
              f'core), {cpu / base if base else float("nan"):.3f} × await')


if __name__ == '__main__':
    main()
