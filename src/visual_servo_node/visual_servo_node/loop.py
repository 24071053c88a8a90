"""The servo loop's bookkeeping, ROS-free: its state, the joints at a frame's time, and each
camera's frame timing and staleness.

``ServoState`` is what the node is doing or how its last job ended; the status message is
its value, ``failed: <reason>`` for a failure.

``JointBuffer`` keeps the last ``span`` seconds of joint_states (by their stamps) and gives the
joints at any time inside it, interpolated, and the measured velocities nearest to it; a frame
this far (``hold``) past the newest joint_states uses them as they are. ``FrameClock`` keeps a
camera's last frame stamps and arrival times: its period (the median stamp interval), the age
of a frame (from its end: a stamp is mid-frame, the SEM contract) and the staleness limit
(``stale_periods`` periods, the period being the longer of the stamp and arrival intervals: a
camera slower than its nominal rate delivers each frame later).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from sem_core.states import JobState

__all__ = ['FrameClock', 'JointBuffer', 'ServoState']


class ServoState(JobState):
    IDLE = 'idle'
    SERVOING = 'servoing'
    CONVERGED = 'converged'
    LOST = 'lost'
    FAILED = 'failed'
    CANCELLED = 'cancelled'
    CALIBRATING = 'calibrating'
    CALIBRATED = 'calibrated'

    def message(self, detail: str = '') -> str:
        """The status message: the value, with the reason of a failure (only a failure
        carries one)."""
        return super().message(detail if self is ServoState.FAILED else '')


class JointBuffer:
    def __init__(self, span: float = 5.0, hold: float = 0.5):
        self.span, self.hold = span, hold
        self._h: deque[tuple[float, np.ndarray, np.ndarray]] = deque()

    def __bool__(self) -> bool:
        return bool(self._h)

    @property
    def newest(self) -> tuple[float, np.ndarray] | None:
        """(stamp, joints) of the newest joint_states."""
        return (self._h[-1][0], self._h[-1][1].copy()) if self._h else None

    def add(self, t: float, q: np.ndarray, qd: np.ndarray) -> str | None:
        """A joint_states stamped ``t``; the reason when it is refused (older than the last
        ones by less than ``span``; older by more is a new clock: the history restarts)."""
        h = self._h
        if h and t < h[-1][0]:
            if h[-1][0] - t <= self.span:
                return f'joint_states {h[-1][0] - t:.3f} s older than the last ones'
            h.clear()
        h.append((t, np.asarray(q, dtype=float), np.asarray(qd, dtype=float)))
        while h and h[0][0] < t - self.span:
            h.popleft()
        return None

    def at(self, t: float) -> np.ndarray | None:
        """Joint positions at time t, interpolated (None when none are near)."""
        h = self._h
        if not h or t < h[0][0] - 0.05 or t > h[-1][0] + self.hold:
            return None
        ts = np.array([e[0] for e in h])
        k = int(np.searchsorted(ts, t))
        if k <= 0:
            return h[0][1].copy()
        if k >= len(h):
            return h[-1][1].copy()
        (t0, q0, _), (t1, q1, _) = h[k - 1], h[k]
        f = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
        return q0 + f * (q1 - q0)

    def lags(self, t: float) -> bool:
        """The joint_states have not reached time t yet, but will soon (within ``span``)."""
        return bool(self._h) and self._h[-1][0] < t <= self._h[-1][0] + self.span

    def velocities_at(self, t: float) -> np.ndarray | None:
        """Measured joint velocities nearest to time t."""
        if not self._h:
            return None
        return min(self._h, key=lambda e: abs(e[0] - t))[2].copy()


class FrameClock:
    def __init__(self, keep: int = 9):
        self.stamps: deque[float] = deque(maxlen=keep)
        self.arrivals: deque[float] = deque(maxlen=keep)

    def add(self, stamp: float, now: float) -> bool:
        """A frame stamped ``stamp`` arrived at ``now``; False (not kept) unless newer."""
        if self.stamps and stamp <= self.stamps[-1]:
            return False
        self.stamps.append(stamp)
        self.arrivals.append(now)
        return True

    @property
    def period(self) -> float | None:
        """The frame period: median interval of the frame stamps [s] (from 3 frames)."""
        if len(self.stamps) < 3:
            return None
        return float(np.median(np.diff(np.array(self.stamps))))

    def age(self, stamp: float, now: float) -> float:
        """Time since the frame ended: the stamp is mid-frame (the SEM contract)."""
        return now - stamp - 0.5 * (self.period or 0.0)

    def max_age(self, stale_periods: float) -> float | None:
        """Frames older than this are stale (None until 3 frames came)."""
        T = self.period
        if T is None or len(self.arrivals) < 3:
            return None
        return stale_periods * max(T, float(np.median(np.diff(np.array(self.arrivals)))))

    def stale(self, stamp: float, now: float, stale_periods: float) -> tuple[float, float] | None:
        """(age, limit) when a frame stamped ``stamp`` is stale at ``now``; None when fresh
        or the limit is not known yet."""
        limit, age = self.max_age(stale_periods), self.age(stamp, now)
        return (age, limit) if limit is not None and age > limit else None

    def silence(self, now: float) -> float | None:
        """Time since the newest frame arrived (None before the first)."""
        return now - self.arrivals[-1] if self.arrivals else None
