"""Start and stop the graph's processes, each in its own process group, never leaking one.

Used by the experiment runner and by the graph-test harness: a process is started with its
output going to a log file, and stopped by SIGINT to its whole group, escalating to SIGTERM and
SIGKILL only when it does not exit in time. Every process still running when the interpreter
exits is stopped by an ``atexit`` hook, so an interrupted test or experiment leaves nothing behind.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ['ManagedProcess', 'ProcessGroup', 'StopResult']

_LIVE: set[ManagedProcess] = set()


@dataclass(frozen=True)
class StopResult:
    returncode: int | None
    seconds: float          # from the first signal to the exit of the group leader
    signal_used: str        # the last signal it took: SIGINT, SIGTERM, SIGKILL or 'none'


class ManagedProcess:
    """One child process in a new session (process group), logging to ``log_path``."""

    def __init__(self, name: str, argv: list[str], log_path: str | os.PathLike,
                 env: dict[str, str] | None = None, cwd: str | os.PathLike | None = None):
        self.name = name
        self.argv = [str(a) for a in argv]
        self.log_path = Path(log_path)
        self.env = env
        self.cwd = cwd
        self.popen: subprocess.Popen | None = None
        self.stop_result: StopResult | None = None

    def start(self) -> ManagedProcess:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        log = open(self.log_path, 'ab', buffering=0)  # noqa: SIM115 - owned by the child
        try:
            self.popen = subprocess.Popen(
                self.argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env=self.env, cwd=self.cwd, start_new_session=True)
        finally:
            log.close()
        _LIVE.add(self)
        return self

    @property
    def pid(self) -> int:
        assert self.popen is not None
        return self.popen.pid

    def running(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    @property
    def returncode(self) -> int | None:
        return None if self.popen is None else self.popen.poll()

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the whole process group (no-op when it is gone)."""
        if self.popen is None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.popen.pid, sig)

    def wait(self, timeout: float) -> int | None:
        assert self.popen is not None
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout: float = 2.0) -> StopResult:
        """SIGINT the group; SIGTERM after ``timeout`` s, SIGKILL after as long again."""
        if self.stop_result is not None:
            return self.stop_result
        if self.popen is None:
            self.stop_result = StopResult(None, 0.0, 'none')
            return self.stop_result
        t0 = time.monotonic()
        used = 'none'
        if self.popen.poll() is None:
            for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, timeout),
                              (signal.SIGKILL, 5.0)):
                self.signal(sig)
                used = signal.Signals(sig).name
                if self.wait(wait) is not None:
                    break
        seconds = time.monotonic() - t0
        # Anything the leader left behind in its group goes too.
        self.signal(signal.SIGKILL)
        self.stop_result = StopResult(self.popen.poll(), seconds, used)
        _LIVE.discard(self)
        return self.stop_result

    def log_text(self, tail_bytes: int = 200_000) -> str:
        try:
            with open(self.log_path, 'rb') as fh:
                fh.seek(0, os.SEEK_END)
                size = fh.tell()
                fh.seek(max(0, size - tail_bytes))
                return fh.read().decode('utf-8', 'replace')
        except OSError:
            return ''


class ProcessGroup:
    """The processes of one graph; stops them in reverse start order."""

    def __init__(self, log_dir: str | os.PathLike, env: dict[str, str] | None = None,
                 cwd: str | os.PathLike | None = None):
        self.log_dir = Path(log_dir)
        self.env = env
        self.cwd = cwd
        self.processes: list[ManagedProcess] = []

    def start(self, name: str, argv: list[str],
              env: dict[str, str] | None = None) -> ManagedProcess:
        merged = dict(self.env if self.env is not None else os.environ)
        merged.update(env or {})
        count = sum(1 for p in self.processes if p.name == name)
        log_name = f'{name}.log' if count == 0 else f'{name}.{count}.log'
        proc = ManagedProcess(name, argv, self.log_dir / log_name, env=merged, cwd=self.cwd)
        self.processes.append(proc.start())
        return proc

    def stop_all(self, timeout: float = 2.0) -> dict[str, StopResult]:
        results = {}
        for proc in reversed(self.processes):
            results[proc.name] = proc.stop(timeout)
        return results

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()


@atexit.register
def _stop_leftovers() -> None:
    for proc in list(_LIVE):
        proc.stop(timeout=1.0)
