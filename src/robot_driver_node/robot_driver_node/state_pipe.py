"""The driver's writes, handed to a process of their own through a pipe (ROS-free side).

rclpy's ``Publisher.publish`` calls ``rcl_publish`` with the interpreter lock held, so a write
that waits in the middleware (about 0.33 s now and then when a participant arrives,
docs/GUARANTEES.md) stops every Python thread of the process that makes it: in the driver,
the control loop and its watchdog. So the driver's control process makes no topic writes: it
packs every state and status into a record and writes it, without ever blocking, to a pipe
read by the writer process (``robot_driver_node.writer``), which publishes them. A blocked
write then delays a state, never a step of the axes.

Records are at most ``PIPE_BUF`` bytes, so each write to the non-blocking pipe is whole or
not at all: when the writer falls behind by more than the pipe holds (1 MiB where the system
allows it, about 4 000 states at 200 Hz, 20 s), records are dropped and counted, and the
control loop goes on. A writer that died is started again, at most once a second, with the
latest status.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import select
import struct
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ['RecordReader', 'State', 'StateWriterProcess', 'pack_state', 'pack_status',
           'unpack']

STATE, STATUS = 1, 2
_HEADER = struct.Struct('<BI')              # kind, payload length
_STATE = struct.Struct('<qB25d')            # stamp [ns], has truth, q, v, true q, xyz + quaternion
MAX_RECORD = select.PIPE_BUF
PIPE_SIZE = 1 << 20
RESTART_AFTER = 1.0                         # s between attempts to start a dead writer again
F_SETPIPE_SZ = getattr(fcntl, 'F_SETPIPE_SZ', 1031)


@dataclass(frozen=True)
class State:
    stamp_ns: int
    position: np.ndarray
    velocity: np.ndarray
    true_position: np.ndarray | None        # simulation only, with the true TCP pose
    tcp_pose: np.ndarray | None             # x, y, z [m], qx, qy, qz, qw


def pack_state(stamp_ns: int, q, v, q_true=None, pose=None) -> bytes:
    truth = q_true is not None and pose is not None
    body = _STATE.pack(int(stamp_ns), truth, *np.asarray(q, float), *np.asarray(v, float),
                       *(np.asarray(q_true, float) if truth else np.zeros(6)),
                       *(np.asarray(pose, float) if truth else np.zeros(7)))
    return _HEADER.pack(STATE, len(body)) + body


def pack_status(message: str, level: str, values: dict[str, Any]) -> bytes:
    body = json.dumps({'message': message, 'level': level, 'values': values},
                      separators=(',', ':'), default=_plain).encode()
    if _HEADER.size + len(body) > MAX_RECORD:
        raise ValueError(f'a status of {len(body)} bytes does not fit a record')
    return _HEADER.pack(STATUS, len(body)) + body


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f'{type(value).__name__} is not a status value')


def unpack(kind: int, body: bytes) -> State | dict:
    if kind == STATUS:
        return json.loads(body)
    if kind != STATE or len(body) != _STATE.size:
        raise ValueError(f'record of kind {kind} and {len(body)} bytes')
    f = _STATE.unpack(body)
    d = np.array(f[2:])
    truth = bool(f[1])
    return State(f[0], d[0:6], d[6:12], d[12:18] if truth else None,
                 d[18:25] if truth else None)


class RecordReader:
    """Whole records from the read end of the pipe; ``None`` at its end (the driver is gone)."""

    def __init__(self, fd: int):
        self._file = os.fdopen(fd, 'rb', buffering=1 << 16)

    def _exactly(self, n: int) -> bytes | None:
        data = self._file.read(n)
        return data if data is not None and len(data) == n else None

    def next(self) -> State | dict | None:
        head = self._exactly(_HEADER.size)
        if head is None:
            return None
        kind, length = _HEADER.unpack(head)
        body = self._exactly(length)
        return None if body is None else unpack(kind, body)

    def close(self) -> None:
        self._file.close()


class StateWriterProcess:
    """Starts the writer process and feeds it records without ever blocking.

    ``argv`` is the writer's command line without the pipe (``--fd N`` is added); ``log`` a
    function of one line for errors (the driver's logger). ``status()`` keeps the node's
    status as ``sem_ros.status.StatusPublisher`` does (message, level, key values) and hands
    the whole of it to the writer each time, so a dropped record loses no key."""

    def __init__(self, argv: Sequence[str], log):
        self.argv = list(argv)
        self._log = log
        self.message, self.level = 'idle', 'ok'
        self.values: dict[str, Any] = {}
        self.dropped = 0                     # records the pipe had no room for
        self.restarts = 0
        self._proc: subprocess.Popen | None = None
        self._fd: int | None = None
        self._t_start = -float('inf')
        self._start()

    def _start(self) -> None:
        self._t_start = time.monotonic()
        r, w = os.pipe()
        try:
            with contextlib.suppress(OSError):    # else the system's default size (64 KiB)
                fcntl.fcntl(w, F_SETPIPE_SZ, PIPE_SIZE)
            os.set_blocking(w, False)
            self._proc = subprocess.Popen([sys.executable, '-m', 'robot_driver_node.writer',
                                           '--fd', str(r), *self.argv], pass_fds=(r,))
        except OSError as exc:
            os.close(w)
            self._log(f'cannot start the writer process: {exc}; joint states are not '
                      'published until it starts')
            return
        finally:
            os.close(r)
        self._fd = w

    def status(self, message: str | None = None, level: str | None = None,
               **values: Any) -> bool:
        if message is not None:
            self.message = message
        if level is not None:
            self.level = level
        self.values.update(values)
        return self.send(pack_status(self.message, self.level, self.values))

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def send(self, record: bytes) -> bool:
        """Hand one record to the writer; False when it was dropped (no room, no writer)."""
        if self._fd is None:                 # gone before: start it again when it is time
            self._writer_gone()
            if self._fd is None:
                self.dropped += 1
                return False
        try:
            os.write(self._fd, record)
            return True
        except BlockingIOError:
            self.dropped += 1
            return False
        except OSError as exc:
            if exc.errno != errno.EPIPE:
                raise
            self._writer_gone()
            self.dropped += 1
            return False

    def _writer_gone(self) -> None:
        if self._fd is not None:
            # its pipe broke: it is exiting (reaped by the next start, if not yet here)
            code = self._proc.poll() if self._proc is not None else None
            how = '' if code is None else f' (code {code})'
            self._log(f'the writer process exited{how}: joint states and status are not '
                      'published; starting it again')
            os.close(self._fd)
            self._fd = None
        if time.monotonic() - self._t_start < RESTART_AFTER:
            return
        self.restarts += 1
        self._start()
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.write(self._fd, pack_status(self.message, self.level, self.values))

    def close(self, timeout: float = 3.0) -> None:
        """Close the pipe (the writer publishes what it holds, then exits) and wait for it."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._proc is None:
            return
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._log(f'the writer process did not exit within {timeout:g} s: killed')
            self._proc.kill()
            self._proc.wait(5.0)
