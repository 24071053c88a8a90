"""Benchmark: does the lab page slow the loops? The camera's frame period and the visual
servo's latency with and without the page open (issue 25: within 5 %).

    .venv/bin/python benchmarks/dashboard.py [--seconds 20] [--rounds 2] [--only COND ...]

The graph: sem_camera_node as shipped (the sphere, 512², 180 ns), robot_driver_node and
visual_servo_node (tracking the sphere after ``set_reference``, not servoing). In each round,
in this order (each round starting one condition later): without the page; with an idle ROS
process (a node and nothing else: what one more participant costs); with a bare reader of
``/sem/image`` (a process whose subscription does nothing: what one more reader of the
frames costs by itself); with a bare
reader of ``/sem/preview`` (the camera's binned copy for viewers, written 20 ms after its
frame); with ``sem_dashboard`` and one page open (it reads the preview, ``frames`` auto;
the page a websocket client that takes every frame it is sent, as a browser does); with
``sem_foxglove_bridge`` and one Foxglove client subscribed to every channel. Measured over
``--seconds`` each:

- the camera's frame period: the median interval between the ``/sem/state`` messages' write
  times (the camera writes a frame's state beside its image);
- the servo's latency: ``/visual_servo/object``'s write time minus its frame's ``/sem/state``
  write time (matched by stamp), median and 95th percentile;
- the frames the page (or the Foxglove client) received per second.

Write times are the publishers' own (DDS source timestamps, the machine's clock), so the
probe's own load does not enter them. Ratios are to the rounds without a page, in the same
process.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

import aiohttp
import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from sem_ros.conversions import stamp_ns
from sem_ros.graph import Graph


class Client(threading.Thread):
    """A page (``kind`` 'page': the lab page's /ws) or a Foxglove client ('foxglove': every
    advertised channel subscribed), counting the binary messages it gets."""

    def __init__(self, url: str, kind: str):
        super().__init__(daemon=True)
        self.url, self.kind, self.binary = url, kind, 0
        self.stop = threading.Event()

    def run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        protocols = ('foxglove.sdk.v1', 'foxglove.websocket.v1') if self.kind == 'foxglove' \
            else ()
        async with aiohttp.ClientSession() as s, s.ws_connect(self.url,
                                                               protocols=protocols) as ws:
            while not self.stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.receive(), 0.2)
                except TimeoutError:
                    continue
                if msg.type == aiohttp.WSMsgType.BINARY:
                    self.binary += 1
                elif msg.type == aiohttp.WSMsgType.TEXT and self.kind == 'foxglove':
                    op = json.loads(msg.data)
                    if op.get('op') == 'advertise':
                        subs = [{'id': ch['id'], 'channelId': ch['id']} for ch in op['channels']]
                        await ws.send_str(json.dumps({'op': 'subscribe',
                                                      'subscriptions': subs}))
                elif msg.type not in (aiohttp.WSMsgType.TEXT, aiohttp.WSMsgType.BINARY):
                    return


READER = '''
import sys
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
rclpy.init()
node = rclpy.create_node('bare_reader')
for topic in sys.argv[1:]:     # none: an idle participant
    node.create_subscription(Image, topic, lambda m: None,
                             QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE))
try:
    rclpy.spin(node)
except Exception:          # terminated: rclpy's shutdown on SIGTERM
    pass
'''
READS = {'idle ROS process': [], 'bare image reader': ['/sem/image'],
         'bare preview reader': ['/sem/preview']}
CONDITIONS = ('no page', 'idle ROS process', 'bare image reader', 'bare preview reader',
              'lab page open', 'Foxglove client')


def url_in_log(proc, marker: str) -> str:
    t_end = time.monotonic() + 30
    while marker not in proc.log_text():
        if time.monotonic() > t_end or not proc.running():
            raise SystemExit(f'no "{marker}" from {proc.name}: {proc.log_text()[-2000:]}')
        time.sleep(0.05)
    return proc.log_text().split(marker)[1].split()[0]


def measure(state, obj, seconds: float) -> tuple[float, float, float]:
    """(frame period median, latency median, latency p95) [s] over the next ``seconds``."""
    n0, m0 = len(state), len(obj)
    time.sleep(seconds)
    st_stamps = [stamp_ns(m.header.stamp) for m in state.messages[n0:]]
    st_src = np.array(state.source_ns[n0:], dtype=float) * 1e-9
    by_stamp = dict(zip(st_stamps, st_src, strict=True))
    lat = [src * 1e-9 - by_stamp[stamp_ns(m.header.stamp)]
           for m, src in zip(obj.messages[m0:], obj.source_ns[m0:], strict=True)
           if stamp_ns(m.header.stamp) in by_stamp]
    period = float(np.median(np.diff(st_src))) if len(st_src) > 2 else float('nan')
    lat_a = np.array(lat) if lat else np.array([np.nan])
    return period, float(np.median(lat_a)), float(np.percentile(lat_a, 95))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=20.0, help='per condition')
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--only', nargs='+', choices=CONDITIONS, default=list(CONDITIONS),
                        help="conditions to run ('no page' always)")
    args = parser.parse_args()
    conditions = [c for c in CONDITIONS if c == 'no page' or c in args.only]
    logs = tempfile.mkdtemp(prefix='dashboard_bench_')
    with Graph(logs, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '91'))) as g:
        state = g.probe.subscribe('/sem/state', JointState)
        obj = g.probe.subscribe('/visual_servo/object', PointStamped)
        vs = g.probe.subscribe('/visual_servo/status', DiagnosticStatus, latched=True)
        g.start_node('sem_camera_node')
        g.start_node('robot_driver_node')
        g.start_node('visual_servo_node')
        vs.wait(lambda m: any(kv.key == 'frames' and int(kv.value) >= 3 for kv in m.values),
                timeout=60, what='frames at the servo')
        t_end = time.monotonic() + 30
        while not g.probe.call('/visual_servo/set_reference', Trigger).success:
            if time.monotonic() > t_end:
                raise SystemExit('set_reference refused for 30 s')
            time.sleep(0.5)
        obj.wait_count(len(obj) + 5, timeout=30)
        rows = []
        for r in range(args.rounds):
            k = r % len(conditions)             # each round starts one condition later
            for cond in conditions[k:] + conditions[:k]:
                proc, client, bare = None, None, None
                if cond in READS:
                    bare = subprocess.Popen([sys.executable, '-c', READER, *READS[cond]],
                                            env=g.env)
                    time.sleep(3.0)                    # matched
                elif cond == 'lab page open':
                    proc = g.start_node('sem_dashboard', '-p', 'port:=0', name=f'dash{r}')
                    url = url_in_log(proc, 'the lab page: ')
                    client = Client(url.replace('http://', 'ws://') + 'ws', 'page')
                elif cond == 'Foxglove client':
                    proc = g.start_node('sem_foxglove_bridge', '-p', 'port:=0',
                                        name=f'fox{r}')
                    client = Client(url_in_log(proc, 'Foxglove WebSocket server: '),
                                    'foxglove')
                if client is not None:
                    client.start()
                    time.sleep(3.0)                    # connected and streaming
                b0 = client.binary if client else 0
                period, lat, p95 = measure(state, obj, args.seconds)
                rate = (client.binary - b0) / args.seconds if client else 0.0
                rows.append((cond, period, lat, p95, rate))
                print(f'round {r + 1}, {cond}: frame period {period * 1e3:.1f} ms, servo '
                      f'latency {lat * 1e3:.1f} ms (p95 {p95 * 1e3:.1f}), client '
                      f'{rate:.1f} messages/s', flush=True)
                if client is not None:
                    client.stop.set()
                    client.join(5)
                if proc is not None:
                    proc.stop()
                if bare is not None:
                    bare.terminate()
                    bare.wait(10)
    base = [r for r in rows if r[0] == 'no page']
    bp = float(np.mean([r[1] for r in base]))
    bl = float(np.mean([r[2] for r in base]))
    print('\n| condition | frame period [ms] | × no page | servo latency median / p95 [ms] '
          '| × no page | client messages/s |')
    print('|---|---|---|---|---|---|')
    for cond in conditions:
        rs = [r for r in rows if r[0] == cond]
        p, lat = float(np.mean([r[1] for r in rs])), float(np.mean([r[2] for r in rs]))
        p95, rate = float(np.mean([r[3] for r in rs])), float(np.mean([r[4] for r in rs]))
        print(f'| {cond} | {p * 1e3:.1f} | {p / bp:.3f} | {lat * 1e3:.1f} / {p95 * 1e3:.1f} | '
              f'{lat / bl:.3f} | {rate:.1f} |')
    print(f'\n(logs: {logs})')


if __name__ == '__main__':
    main()
