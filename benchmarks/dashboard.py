"""Benchmark: does the lab page slow the loops? The camera's frame period and the visual
servo's latency with and without the page open (issue 25: within 5 %).

    .venv/bin/python benchmarks/dashboard.py [--seconds 20] [--rounds 2] [--only COND ...]
    .venv/bin/python benchmarks/dashboard.py --toggle page|browser|foxglove|page-node [--cycles 40]
        [--half 5]

The graph: sem_camera_node as shipped (the sphere, 512², 180 ns), robot_driver_node and
visual_servo_node (tracking the sphere after ``set_reference``, not servoing). In each round,
in this order (each round starting one condition later): without the page; with an idle ROS
process (a node and nothing else: what one more participant costs); with a bare reader of
``/sem/image`` (a process whose subscription does nothing: what one more reader of the
frames costs by itself); with a bare
reader of ``/sem/preview`` (the camera's binned copy for viewers, written 20 ms after its
frame); with ``sem_dashboard`` and no page open (it then reads no frame: what the server's
presence costs); with ``sem_dashboard`` and one page open (it reads the preview, ``frames`` auto;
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

With ``--toggle``, the viewer (``sem_dashboard`` or ``sem_foxglove_bridge``) runs throughout
and its client comes and goes: in each of ``--cycles`` cycles the page is closed for
``--half`` seconds and open for as long (open first in every other cycle, so that a slow
drift of the machine enters both alike), each half measured from 1 s after the change (the
subscriptions made or gone). This is "with and without the page open" (issue 25) measured
against the drift that the rounds above cannot separate from a 5 % effect: per cycle the
ratio of the open half's median latency to the closed half's, and over the cycles their
geometric mean with a 95 % interval (t distribution). ``--toggle browser`` opens the page
in headless Chromium (kept running; about:blank while closed), which also decodes and draws
every frame on this machine's two cores. ``--toggle page-node`` starts and
stops the page's node itself by turns, no page open: what its presence costs.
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
VIEWERS = {'lab page open': 'page', 'Foxglove client': 'foxglove',
           'lab page, none open': 'page'}
CONDITIONS = ('no page', 'idle ROS process', 'bare image reader', 'bare preview reader',
              'lab page, none open', 'lab page open', 'Foxglove client')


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


class Browser:
    """Headless Chromium (Debian's chromium and chromium-driver, driven by selenium, as the
    page's browser test does) that shows the page or a blank one: the browser stays, only
    the page is opened and closed."""

    def __init__(self):
        import shutil

        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
        chromium, driver = shutil.which('chromium'), shutil.which('chromedriver')
        if not chromium or not driver:
            raise SystemExit('no chromium and chromedriver here (apt-get install chromium '
                             'chromium-driver)')
        opts = webdriver.ChromeOptions()
        opts.binary_location = chromium
        for arg in ('--headless=new', '--no-sandbox', '--disable-gpu',
                    '--disable-dev-shm-usage', '--window-size=1400,1000'):
            opts.add_argument(arg)
        self.b = webdriver.Chrome(service=Service(driver), options=opts)

    def open(self, url: str) -> None:
        self.b.get(url)

    def frames(self) -> int:
        """Frames the open page has drawn (its canvas' count)."""
        n = self.b.execute_script(
            "const c = document.getElementById('image'); return c ? c.dataset.frames : 0")
        return int(n or 0)

    def close(self) -> None:
        self.b.get('about:blank')


def start_viewer(g, kind: str, name: str):
    """(the viewer's process, its client's URL) for kind 'page', 'browser' (the page's own
    URL) or 'foxglove'."""
    if kind in ('page', 'browser'):
        proc = g.start_node('sem_dashboard', '-p', 'port:=0', name=name)
        url = url_in_log(proc, 'the lab page: ')
        return proc, url if kind == 'browser' else url.replace('http://', 'ws://') + 'ws'
    proc = g.start_node('sem_foxglove_bridge', '-p', 'port:=0', name=name)
    return proc, url_in_log(proc, 'Foxglove WebSocket server: ')


def toggle(g, state, obj, kind: str, cycles: int, half: float) -> None:
    """The viewer running throughout, its client open and closed by turns (``--toggle``
    page or foxglove); or (``page-node``) the page's node itself started and stopped by
    turns, no page open."""
    node_only = kind == 'page-node'
    proc, url = (None, '') if node_only else start_viewer(g, kind, f'{kind}_toggled')
    browser = Browser() if kind == 'browser' else None
    time.sleep(3.0)
    ratios, periods, opened, closed, rates = [], [], [], [], []

    def open_half(c: int):
        """Open the page (or start the node); (its count of frames or messages, close)."""
        if node_only:
            node, _ = start_viewer(g, 'page', f'page{c}')
            time.sleep(2.0)                              # started, in the graph
            return (lambda: 0), node.stop
        if browser is not None:
            browser.open(url)
            return browser.frames, browser.close
        client = Client(url, kind)
        client.start()

        def close() -> None:
            client.stop.set()
            client.join(15)                              # closed before the next half
        return (lambda: client.binary), close

    for c in range(cycles):
        got = {}
        for is_open in ((True, False) if c % 2 else (False, True)):
            count, close = open_half(c) if is_open else ((lambda: 0), None)
            time.sleep(1.0)                              # subscribed, or unsubscribed
            n0 = count()
            got[is_open] = measure(state, obj, half)
            if close is not None:
                rates.append((count() - n0) / half)
                close()
        ratios.append(got[True][1] / got[False][1])
        periods.append(got[True][0] / got[False][0])
        opened.append(got[True][1])
        closed.append(got[False][1])
        print(f'cycle {c + 1}/{cycles}: servo latency closed {got[False][1] * 1e3:.2f} ms, '
              f'open {got[True][1] * 1e3:.2f} ms (× {ratios[-1]:.3f}); frame period '
              f'× {periods[-1]:.4f}; client {rates[-1]:.1f} messages/s', flush=True)
    if browser is not None:
        browser.b.quit()
    if not node_only:
        proc.stop()
    from scipy import stats
    logr = np.log(ratios)
    half_width = stats.t.ppf(0.975, len(logr) - 1) * logr.std(ddof=1) / np.sqrt(len(logr))
    mean = float(np.exp(logr.mean()))
    print(f'\n{kind} open × closed over {cycles} cycles of {half:g} s + {half:g} s: servo '
          f'latency × {mean:.3f} (95 % interval {np.exp(logr.mean() - half_width):.3f}–'
          f'{np.exp(logr.mean() + half_width):.3f}); medians {np.median(closed) * 1e3:.2f} '
          f'ms closed, {np.median(opened) * 1e3:.2f} ms open; frame period × '
          f'{float(np.exp(np.mean(np.log(periods)))):.4f}; client {np.mean(rates):.1f} '
          f'messages/s')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=20.0, help='per condition')
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--only', nargs='+', choices=CONDITIONS, default=list(CONDITIONS),
                        help="conditions to run ('no page' always)")
    parser.add_argument('--toggle', choices=('page', 'browser', 'foxglove', 'page-node'),
                        help='the viewer running throughout, its client (browser: the page '
                             'in headless Chromium) open and closed by turns; page-node: the '
                             'page\'s node started and stopped by turns')
    parser.add_argument('--cycles', type=int, default=40, help='with --toggle')
    parser.add_argument('--half', type=float, default=5.0,
                        help='with --toggle: seconds measured open, and as many closed')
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
        if args.toggle:
            toggle(g, state, obj, args.toggle, args.cycles, args.half)
            print(f'\n(logs: {logs})')
            return
        rows = []
        for r in range(args.rounds):
            k = r % len(conditions)             # each round starts one condition later
            for cond in conditions[k:] + conditions[:k]:
                proc, client, bare = None, None, None
                if cond in READS:
                    bare = subprocess.Popen([sys.executable, '-c', READER, *READS[cond]],
                                            env=g.env)
                    time.sleep(3.0)                    # matched
                elif cond in VIEWERS:
                    proc, url = start_viewer(g, VIEWERS[cond], f'{VIEWERS[cond]}{r}')
                    if cond.endswith('open'):
                        client = Client(url, VIEWERS[cond])
                    else:
                        time.sleep(3.0)                # started, nobody watching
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
