"""The lab page's web server, ROS-free: aiohttp in a thread of its own.

- ``GET /``: the page (``static/index.html``), ``GET /static/...``: its script and style,
  all shipped in the package (nothing is fetched from elsewhere);
- ``GET /ws``: one websocket per open page. The server sends JSON text messages (each with a
  ``type``) and the frames as binary JPEG messages, each right after the ``frame`` JSON that
  describes it. A page that keeps up gets every frame sent; one that lags gets the newest
  (frames in between are dropped for that page only, never queued). On connecting, a page
  gets the last message of every ``key`` at once (statuses, curves, the last frame), so a
  page opened late shows the outcome of the last job.
- The page sends commands as JSON ``{"id": n, "cmd": "...", "args": {...}}``; ``on_command``
  (called in the server's thread: hand it over, do not block) gets (client, message), and the
  answer goes back with ``reply(client, {"id": n, "ok": …, "message": …})``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

__all__ = ['STATIC', 'PageServer']

STATIC = Path(__file__).resolve().parent / 'static'


class _Client:
    def __init__(self, ws: web.WebSocketResponse, number: int):
        self.ws, self.number = ws, number
        self.texts: asyncio.Queue[str] = asyncio.Queue(maxsize=1000)
        self.frame: tuple[str, bytes] | None = None      # the newest frame not yet sent
        self.wake = asyncio.Event()
        self.sent = 0


class PageServer:
    def __init__(self, host: str, port: int, on_command: Callable[[int, dict], None],
                 log: Callable[[str], None] = print, static: Path = STATIC):
        self.host, self.port = host, port
        self.on_command, self.log, self.static = on_command, log, static
        self.clients: dict[int, _Client] = {}
        self.latest: dict[str, str] = {}          # key -> the last JSON text of that key
        self.last_frame: tuple[str, bytes] | None = None
        self._numbers = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    # -- lifecycle (any thread) ------------------------------------------------------------

    def start(self, timeout: float = 10.0) -> None:
        """Serve; returns once listening (``port`` is then the bound one), raises OSError
        when the address cannot be had."""
        self._thread = threading.Thread(target=self._run, name='sem_dashboard_http',
                                        daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise OSError(f'the web server did not start within {timeout:g} s')
        if self._error is not None:
            raise OSError(f'cannot serve on {self.host}:{self.port}: {self._error}')

    @property
    def url(self) -> str:
        return f'http://{self.host}:{self.port}/'

    def stop(self, timeout: float = 5.0) -> None:
        loop = self._loop
        if loop is None or not loop.is_running():
            return
        fut = asyncio.run_coroutine_threadsafe(self._shutdown(), loop)
        with contextlib.suppress(Exception):            # stopping anyway
            fut.result(timeout)
        loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(timeout)

    # -- sending (any thread) --------------------------------------------------------------

    def send(self, message: dict, key: str | None = None) -> None:
        """A JSON message to every page; with ``key``, kept for pages that open later."""
        text = _json(message)
        if key is not None:
            self.latest[key] = text
        self._call(self._broadcast, text)

    def send_frame(self, meta: dict, jpeg: bytes) -> None:
        frame = (_json(dict(meta, type='frame')), jpeg)
        self.last_frame = frame
        self._call(self._offer_frame, frame)

    def reply(self, client: int, message: dict) -> None:
        text = _json(dict(message, type='reply'))
        self._call(self._to_client, client, text)

    @property
    def frames_sent(self) -> dict[int, int]:
        return {n: c.sent for n, c in list(self.clients.items())}

    def _call(self, fn, *args) -> None:
        loop = self._loop
        if loop is not None and loop.is_running():
            loop.call_soon_threadsafe(fn, *args)

    # -- the server's thread -----------------------------------------------------------------

    def _run(self) -> None:
        loop = self._loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._serve())
        except BaseException as exc:                     # told to start()
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        try:
            loop.run_forever()
        finally:
            loop.close()

    async def _serve(self) -> None:
        app = web.Application()
        app.router.add_get('/', self._index)
        app.router.add_get('/ws', self._websocket)
        app.router.add_static('/static/', self.static, show_index=False)
        self._runner = web.AppRunner(app, access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        server = site._server
        sockets = getattr(server, 'sockets', None) or []
        if sockets:
            self.port = sockets[0].getsockname()[1]

    async def _shutdown(self) -> None:
        for c in list(self.clients.values()):
            await c.ws.close()
        if self._runner is not None:
            await self._runner.cleanup()

    async def _index(self, request: web.Request) -> web.StreamResponse:
        return web.FileResponse(self.static / 'index.html')

    async def _websocket(self, request: web.Request) -> web.StreamResponse:
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=1 << 16)
        await ws.prepare(request)
        self._numbers += 1
        client = self.clients[self._numbers] = _Client(ws, self._numbers)
        for text in list(self.latest.values()):
            client.texts.put_nowait(text)
        client.frame = self.last_frame
        client.wake.set()
        sender = asyncio.ensure_future(self._sender(client))
        try:
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
                    continue
                try:
                    command = json.loads(msg.data)
                    if not isinstance(command, dict) or not isinstance(command.get('cmd'),
                                                                      str):
                        raise ValueError('a command is {"id": n, "cmd": "...", "args": {}}')
                except ValueError as exc:
                    self._to_client(client.number, json.dumps(
                        {'type': 'reply', 'id': None, 'ok': False,
                         'message': f'refused: not a command ({exc})'}))
                    continue
                self.on_command(client.number, command)
        finally:
            sender.cancel()
            self.clients.pop(client.number, None)
        return ws

    async def _sender(self, client: _Client) -> None:
        ws = client.ws
        try:
            while not ws.closed:
                await client.wake.wait()
                client.wake.clear()
                while not client.texts.empty():
                    await ws.send_str(client.texts.get_nowait())
                frame, client.frame = client.frame, None
                if frame is not None:
                    await ws.send_str(frame[0])
                    await ws.send_bytes(frame[1])
                    client.sent += 1
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            return

    def _broadcast(self, text: str) -> None:
        for c in list(self.clients.values()):
            self._queue(c, text)

    def _to_client(self, number: int, text: str) -> None:
        c = self.clients.get(number)
        if c is not None:
            self._queue(c, text)

    def _queue(self, c: _Client, text: str) -> None:
        try:
            c.texts.put_nowait(text)
        except asyncio.QueueFull:            # a page that reads nothing: drop its oldest
            c.texts.get_nowait()
            c.texts.put_nowait(text)
        c.wake.set()

    def _offer_frame(self, frame: tuple[str, bytes]) -> None:
        for c in list(self.clients.values()):
            c.frame = frame                   # the newest replaces one not yet sent
            c.wake.set()


def _json(message: dict) -> str:
    return json.dumps(_clean(message), allow_nan=False)


def _clean(value: Any):
    """Plain JSON values: numpy scalars as numbers, tuples as lists, non-finite floats as
    null (JSON has no NaN), anything else as its text."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return value
    try:
        f = float(value)
    except (TypeError, ValueError):
        return str(value)
    return f if math.isfinite(f) else None
