"""Work a node must not do in its callbacks (a fit of seconds).

``Background`` runs one job at a time in a worker thread; the node polls it from a timer and
gets the result or the exception there, so that frames, joints and services keep being served
and a failing job never stops the node.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

__all__ = ['Background']


class Background:
    def __init__(self, name: str):
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
        self._future: Future | None = None
        self.tag: Any = None

    @property
    def busy(self) -> bool:
        return self._future is not None

    def start(self, fn: Callable, *args, tag: Any = None) -> None:
        if self._future is not None:
            raise RuntimeError('a background job is already running')
        self.tag = tag
        self._future = self._pool.submit(fn, *args)

    def drop(self) -> None:
        """Forget the running job (it finishes unused)."""
        self._future = None
        self.tag = None

    def poll(self) -> tuple[Any, Any, BaseException | None] | None:
        """None while running or idle; (tag, result, None) or (tag, None, error) once done."""
        f = self._future
        if f is None or not f.done():
            return None
        self._future, tag, self.tag = None, self.tag, None
        try:
            return tag, f.result(), None
        except Exception as exc:             # the job's failure, reported to the node
            return tag, None, exc

    def wait(self, timeout: float) -> tuple[Any, Any, BaseException | None] | None:
        """``poll()`` after waiting up to ``timeout`` s for the running job (at a node's
        shutdown: what must finish before the process ends)."""
        f = self._future
        if f is not None:
            try:
                f.exception(timeout=timeout)
            except TimeoutError:
                return None
        return self.poll()
