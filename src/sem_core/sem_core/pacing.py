"""Simulated time that waits for the slowest consumer (ROS-free): the pacing of ``sem_clock``.

A free-running simulation clock at a real-time factor outruns the graph when the machine
cannot keep up (two cores, other load): frames come seconds of simulated time late, the servo
refuses them as stale, the robot coasts on its watchdog and the object is lost. Simulators
pace their clock on their sensors instead (Gazebo's lockstep); so does ``PacedClock``: a
consumer *marks* the stamp of the last message it produced (a camera frame, a tracked
object), and simulated time never runs more than ``max_lag`` ahead of the oldest mark (or
three of that producer's own intervals between stamps, if longer: a slow scan is not a
lag, and its next frame needs the clock past its end). While
held, time stands still and then runs on from where it stood (never backwards, never a jump).
A mark not renewed for ``max_hold`` of wall time no longer holds the clock: its producer has
stopped (no tracking, a killed node), and a graph must not freeze for it.
"""

from __future__ import annotations

import math

__all__ = ['PacedClock']


class PacedClock:
    def __init__(self, start_ns: int, wall_ns: int, real_time_factor: float,
                 max_lag: float = 2.0, max_hold: float = 2.0):
        if not (math.isfinite(real_time_factor) and real_time_factor > 0):
            raise ValueError(f'real_time_factor must be > 0, got {real_time_factor!r}')
        self._sim0, self._wall0 = int(start_ns), int(wall_ns)
        self.rtf = float(real_time_factor)
        self.max_lag_ns = int(max_lag * 1e9)        # simulated
        self.max_hold_ns = int(max_hold * 1e9)      # wall
        # name -> (stamp, wall time of receipt, the producer's interval between stamps)
        self.marks: dict[str, tuple[int, int, int]] = {}
        self.last_ns = int(start_ns)
        self.held_ns = 0                            # wall time spent held, in all
        self.holder = ''                            # the mark holding the clock now, if any
        self._held_since: int | None = None

    def set_rate(self, real_time_factor: float, wall_ns: int) -> None:
        """A new real-time factor from ``wall_ns`` on; time stays continuous."""
        now = self.now(wall_ns)
        self._sim0, self._wall0 = now, int(wall_ns)
        self.rtf = float(real_time_factor)

    def mark(self, name: str, stamp_ns: int, wall_ns: int) -> None:
        """``name`` produced a message stamped ``stamp_ns`` (simulated) at ``wall_ns``."""
        old = self.marks.get(name)
        if old is None:
            self.marks[name] = (int(stamp_ns), int(wall_ns), 0)
        elif stamp_ns >= old[0]:
            step = int(stamp_ns) - old[0]
            self.marks[name] = (int(stamp_ns), int(wall_ns), step if step > 0 else old[2])

    def now(self, wall_ns: int) -> int:
        """Simulated time at ``wall_ns``: the free-running time unless a live mark is more
        than ``max_lag`` behind it; monotonic."""
        free = self._sim0 + int((wall_ns - self._wall0) * self.rtf)
        limit, holder = math.inf, ''
        for name, (stamp, seen, step) in self.marks.items():
            lag = max(self.max_lag_ns, 3 * step)
            if wall_ns - seen <= self.max_hold_ns and stamp + lag < limit:
                limit, holder = stamp + lag, name
        if free > limit:
            t = max(int(limit), self.last_ns)
            self._sim0, self._wall0 = t, int(wall_ns)    # run on from here once released
            if self._held_since is None:
                self._held_since = int(wall_ns)
            self.holder = holder
        else:
            t = max(free, self.last_ns)
            if self._held_since is not None:
                self.held_ns += int(wall_ns) - self._held_since
                self._held_since = None
            self.holder = ''
        self.last_ns = t
        return t

    def live(self, wall_ns: int) -> list[str]:
        """The marks that can hold the clock now (renewed within ``max_hold``), by name."""
        return sorted(name for name, (_, seen, _) in self.marks.items()
                      if wall_ns - seen <= self.max_hold_ns)

    def held(self, wall_ns: int) -> float:
        """Wall seconds spent held so far (the current hold included)."""
        extra = 0 if self._held_since is None else int(wall_ns) - self._held_since
        return (self.held_ns + extra) * 1e-9
