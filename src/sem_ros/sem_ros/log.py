"""Logging that a flood cannot turn into a flood of lines."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

__all__ = ['RateLimitedLog']


class RateLimitedLog:
    """At most one message per kind every ``period`` seconds of wall time. With
    ``count_quiet`` the next line of a kind says how many of it were not logged."""

    def __init__(self, log: Callable[[str], None], period: float = 10.0,
                 count_quiet: bool = False):
        self.log, self.period, self.count_quiet = log, period, count_quiet
        self._last: dict[str, float] = {}
        self._quiet: dict[str, int] = {}

    def __call__(self, kind: str, text: str) -> bool:
        now = time.monotonic()
        if now - self._last.get(kind, -math.inf) < self.period:
            self._quiet[kind] = self._quiet.get(kind, 0) + 1
            return False
        self._last[kind] = now
        quiet = self._quiet.pop(kind, 0)
        self.log(text + (f' ({quiet} more like it not logged)'
                         if self.count_quiet and quiet else ''))
        return True
