"""Benchmark: the CPU an rclpy executor spends per message, as the graph's nodes see them.

    ROS_DOMAIN_ID=64 .venv/bin/python benchmarks/executor_overhead.py [--seconds 10]

A publisher process sends three JointState topics every 5 ms of wall time (600 messages/s,
the robot's three streams at 20 Hz of simulated time at real-time factor 10) and /clock at
50 Hz of wall time, advancing 10 simulated seconds per wall second. A subscriber process,
with use_sim_time, the three subscriptions, fifteen more that never receive (a node's other
inputs: the wait set grows with them) and a 20 Hz timer of simulated time, spins for the given
time; it is run once with rclpy's SingleThreadedExecutor (the baseline) and once with the
EventsExecutor that ``sem_ros.runner`` uses. Prints, per executor, the messages taken, the
timer's ticks and the subscriber's CPU seconds, per message and as a ratio to the baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

TOPICS = 3
IDLE = 15


def publish(seconds: float) -> None:
    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('executor_bench_pub')
    pubs = [node.create_publisher(JointState, f'bench/joints_{i}', 50) for i in range(TOPICS)]
    clock = node.create_publisher(Clock, '/clock', 10)
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        for p in pubs:
            p.publish(JointState(name=[f'j{j}' for j in range(1, 7)], position=[0.0] * 6))
        if k % 4 == 0:
            ns = int((time.monotonic() - t0) * 10 * 1e9)
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = ns // 10**9, ns % 10**9
            clock.publish(msg)
        k += 1
        time.sleep(0.005)
    node.destroy_node()
    rclpy.shutdown()


def subscribe(kind: str, seconds: float) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('executor_bench_sub',
                             parameter_overrides=[Parameter('use_sim_time', value=True)])
    count = {'messages': 0, 'ticks': 0}

    def take(_msg) -> None:
        count['messages'] += 1

    def tick() -> None:
        count['ticks'] += 1
    for i in range(TOPICS):
        node.create_subscription(JointState, f'bench/joints_{i}', take, 50)
    for i in range(IDLE):
        node.create_subscription(JointState, f'bench/idle_{i}', take, 10)
    node.create_timer(0.05, tick)
    executor = SingleThreadedExecutor() if kind == 'single_threaded' else EventsExecutor()
    executor.add_node(node)
    t0, c0 = time.monotonic(), time.process_time()
    while time.monotonic() - t0 < seconds:
        executor.spin_once(timeout_sec=0.05)
    cpu = time.process_time() - c0
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.shutdown()
    return {'executor': kind, 'cpu_s': cpu, **count}


def run_pair(kind: str, seconds: float) -> dict:
    me = os.path.abspath(__file__)
    pub = subprocess.Popen([sys.executable, me, '--role', 'pub', '--seconds',
                            str(seconds + 3.0)])
    try:
        out = subprocess.run([sys.executable, me, '--role', kind, '--seconds', str(seconds)],
                             check=True, capture_output=True, text=True, timeout=seconds + 60)
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        try:
            pub.wait(timeout=30)          # it stops by itself 3 s after the subscriber
        except subprocess.TimeoutExpired:
            pub.kill()
            pub.wait()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--role', default='bench',
                    choices=['bench', 'pub', 'single_threaded', 'events'])
    a = ap.parse_args()
    if a.role == 'pub':
        publish(a.seconds)
        return 0
    if a.role != 'bench':
        print(json.dumps(subscribe(a.role, a.seconds)))
        return 0
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rows = [run_pair(kind, a.seconds) for kind in ('single_threaded', 'events')]
    base = rows[0]['cpu_s']
    print(f'subscriber: {TOPICS} topics at 200 messages/s each, {IDLE} idle subscriptions, a '
          f'20 Hz timer of simulated time (factor 10), {a.seconds:g} s of wall time')
    print('| executor | messages | timer ticks | CPU [s] | CPU per message [µs] | ratio |')
    print('|---|---|---|---|---|---|')
    for r in rows:
        per = r['cpu_s'] / max(r['messages'], 1) * 1e6
        print(f"| {r['executor']} | {r['messages']} | {r['ticks']} | {r['cpu_s']:.2f} | "
              f"{per:.0f} | {r['cpu_s'] / base:.2f} |")
    return 0


if __name__ == '__main__':
    sys.exit(main())
