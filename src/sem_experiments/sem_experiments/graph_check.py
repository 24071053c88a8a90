"""The ``graph`` experiment: the whole node graph up, recorded, and down again.

Starts the recorder and the five nodes through scripts/run_node.sh, waits for every node's
status, records ``--duration`` seconds, stops the recorder (SIGINT: the bag is finalised), then
every node, and prints each recorded topic with its type and message count.
"""

from __future__ import annotations

import argparse
import signal
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticStatus

from sem_core.bag import BagReader
from sem_experiments import ExperimentFailed
from sem_ros.graph import Graph, WaitTimeout

NODES = {
    'sem_camera_node': '/sem/status',
    'robot_driver_node': '/robot/status',
    'autofocus_node': '/autofocus/status',
    'visual_servo_node': '/visual_servo/status',
    'calibration_node': '/calibration/status',
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--duration', type=float, default=5.0, help='seconds to record')


def run(args, out: Path, say) -> dict:
    bag = out / 'bag'
    with Graph(out / 'logs') as graph:
        say(f'ROS_DOMAIN_ID {graph.domain_id}, localhost discovery')
        recorder = graph.start_script('record.sh', str(bag), name='recorder')
        inboxes = {}
        for package, topic in NODES.items():
            inboxes[package] = graph.probe.subscribe(topic, DiagnosticStatus, latched=True)
            graph.start_node(package)
        for k, (package, inbox) in enumerate(inboxes.items(), 1):
            try:
                msg = inbox.wait(timeout=30, what=f'status from {package}')
            except WaitTimeout as exc:
                raise ExperimentFailed(f'{package} did not start: {exc}') from None
            say(f'node {k}/{len(NODES)} up: {package} ({NODES[package]}: {msg.message})')
        say(f'recording the graph for {args.duration:.1f} s')
        time.sleep(args.duration)
        recorder.signal(signal.SIGINT)
        if recorder.wait(10) != 0:
            raise ExperimentFailed(f'recorder did not finish cleanly:\n{recorder.log_text()}')
        results = graph.close()
    unclean = {n: r for n, r in results.items() if r.returncode != 0 or r.seconds > 2.0}
    for name, r in results.items():
        say(f'stopped {name}: exit {r.returncode} after {r.seconds:.2f} s ({r.signal_used})')
    with BagReader(bag) as reader:
        topics = reader.topics()
    width = max(len(t.name) for t in topics)
    print(f'\n{"topic":{width}s}  {"type":40s} messages')
    for t in topics:
        print(f'{t.name:{width}s}  {t.msgtype:40s} {t.count:8d}')
    print()
    if unclean:
        raise ExperimentFailed(f'not stopped cleanly within 2 s: {", ".join(unclean)}')
    return {'bag': str(bag), 'duration_s': args.duration,
            'topics': {t.name: {'type': t.msgtype, 'count': t.count} for t in topics},
            'stops': {n: {'exit': r.returncode, 'seconds': r.seconds}
                      for n, r in results.items()}}
