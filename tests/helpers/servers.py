"""The viewer nodes in tests: the address one logs once it serves (the lab page, the Foxglove
bridge), what it reads of the graph, and a websocket client of the lab page."""

from __future__ import annotations

import asyncio
import json
import threading
import time

import aiohttp

# the streams a viewer reads only while someone watches
WATCHED = ('/joint_states', '/sem/image', '/sem/preview', '/sem/state', '/visual_servo/object')


def readers(graph, node: str, timeout: float = 10.0) -> list[str]:
    """Which of the ``WATCHED`` streams the node ``node`` subscribes to now (the graph's
    view, once the node is discovered)."""
    t_end = time.monotonic() + timeout
    while node not in graph.probe.node.get_node_names():
        assert time.monotonic() < t_end, f'{node} not discovered within {timeout:g} s'
        time.sleep(0.05)
    subs = graph.probe.node.get_subscriber_names_and_types_by_node(node, '/')
    return sorted(t for t, _ in subs if t in WATCHED)


def wait_until(pred, timeout: float, what: str) -> None:
    t_end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < t_end, f'not within {timeout:g} s: {what}'
        time.sleep(0.05)


def url_in_log(proc, marker: str, timeout: float = 30.0) -> str:
    """The first word after ``marker`` in the process' log, once it is there."""
    t_end = time.monotonic() + timeout
    while marker not in proc.log_text():
        assert time.monotonic() < t_end and proc.running(), proc.log_text()[-3000:]
        time.sleep(0.05)
    return proc.log_text().split(marker)[1].split()[0]


class Page:
    """A websocket client of the page, in a thread of its own (the tests are not async)."""

    def __init__(self, url: str):
        self.url, self.texts, self.frames, self.sent = url, [], [], []
        self._loop = asyncio.new_event_loop()
        self._stop = threading.Event()
        self._ws = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        t_end = time.monotonic() + 10
        while self._ws is None:
            assert time.monotonic() < t_end, f'no websocket to {url}'
            time.sleep(0.02)

    def _run(self):
        self._loop.run_until_complete(self._main())

    async def _main(self):
        async with aiohttp.ClientSession() as s, s.ws_connect(self.url) as ws:
            self._ws = ws
            while not self._stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.receive(), 0.2)
                except TimeoutError:
                    continue
                if msg.type == aiohttp.WSMsgType.BINARY:
                    self.frames.append((time.monotonic(), msg.data))
                elif msg.type == aiohttp.WSMsgType.TEXT:
                    self.texts.append(json.loads(msg.data))
                else:
                    break

    def send(self, cmd: str, **args) -> int:
        n = len(self.sent) + 1
        self.sent.append(cmd)
        text = json.dumps({'id': n, 'cmd': cmd, 'args': args})
        asyncio.run_coroutine_threadsafe(self._ws.send_str(text), self._loop).result(5)
        return n

    def reply(self, n: int, timeout: float = 20.0) -> dict:
        return self.wait(lambda m: m['type'] == 'reply' and m.get('id') == n, timeout,
                         f'the reply to command {n}')

    def wait(self, pred, timeout: float = 20.0, what: str = 'a message') -> dict:
        t_end, i = time.monotonic() + timeout, 0
        while time.monotonic() < t_end:
            while i < len(self.texts):
                if pred(self.texts[i]):
                    return self.texts[i]
                i += 1
            time.sleep(0.02)
        raise AssertionError(f'no {what} within {timeout:g} s; last: {self.texts[-3:]}')

    def close(self):
        self._stop.set()
        self._thread.join(5)
