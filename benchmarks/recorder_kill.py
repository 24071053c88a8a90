"""Benchmark: what a recorder killed with SIGKILL keeps.

    .venv/bin/python benchmarks/recorder_kill.py [--trials 5]

Starts robot_driver_node (/joint_states at 200 Hz, small messages: the chunks close by time,
not size) and, per trial, scripts/record.sh on /joint_states; after 3-5 s (random) the
recorder is killed with SIGKILL. The bag, read as it is (no footer, no metadata.yaml), is
compared with what a subscriber in this process received up to the kill: the messages lost,
as a count and as the span of stream time they covered. The baseline is a recorder stopped
with SIGINT in the same run (it loses nothing).
"""

from __future__ import annotations

import argparse
import random
import signal
import statistics
import tempfile
import time
from pathlib import Path

from sensor_msgs.msg import JointState

from sem_core.bag import BagReader, deserialize
from sem_ros.conversions import stamp_ns
from sem_ros.graph import Graph


def stamps_in(bag: Path) -> list[int]:
    with BagReader(bag) as reader:
        return [stamp_ns(deserialize(m.data, m.msgtype).header.stamp)
                for m in reader.messages(['/joint_states'])]


def trial(graph: Graph, joints, bag: Path, sig: int, seconds: float) -> tuple[int, float]:
    rec = graph.start_script('record.sh', str(bag), '/joint_states', name=bag.name)
    t_end = time.monotonic() + 60
    while 'recording /joint_states' not in rec.log_text():
        assert rec.running() and time.monotonic() < t_end, rec.log_text()
        time.sleep(0.01)
    time.sleep(seconds)
    rec.signal(sig)
    last_seen = stamp_ns(joints.last.header.stamp)
    rec.wait(10)
    kept = stamps_in(bag)
    if not kept:
        raise SystemExit(f'{bag.name}: nothing recorded\n{rec.log_text()}')
    lost = [t for t in (stamp_ns(m.header.stamp) for m in joints.messages[-2000:])
            if kept[-1] < t <= last_seen]
    return len(lost), max(0, last_seen - kept[-1]) * 1e-9     # SIGINT: it drains, up to 1.5 s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--trials', type=int, default=5)
    args = parser.parse_args()
    rng = random.Random(7)
    with tempfile.TemporaryDirectory() as tmp, Graph(Path(tmp) / 'logs') as graph:
        joints = graph.probe.subscribe('/joint_states', JointState)
        graph.start_node('robot_driver_node')
        joints.wait_count(50, timeout=30)
        base = trial(graph, joints, Path(tmp) / 'sigint', signal.SIGINT, 3.0)
        runs = [trial(graph, joints, Path(tmp) / f'kill{k}', signal.SIGKILL,
                      rng.uniform(3.0, 5.0)) for k in range(args.trials)]
    print('| recorder of /joint_states (200 Hz) | messages lost | stream time lost |')
    print('|---|---|---|')
    print(f'| SIGINT (baseline) | {base[0]} | {base[1] * 1e3:.0f} ms |')
    n = [r[0] for r in runs]
    t = [r[1] for r in runs]
    print(f'| SIGKILL, {len(runs)} trials (median / max) | {statistics.median(n):.0f} / {max(n)} '
          f'| {statistics.median(t) * 1e3:.0f} / {max(t) * 1e3:.0f} ms |')


if __name__ == '__main__':
    main()
