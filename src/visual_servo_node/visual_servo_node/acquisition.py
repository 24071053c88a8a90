"""Stage walks for calibration (ROS-free): visit joint set-points, grab one frame at each.

The robot is sent to each set-point by position control, approached from the same side each
time (a via-point ``approach`` before it, larger than the stages' backlash, so the play is
always taken up the same way); once the joints are within ``tolerance`` of it and still, the
first frame that *started* at least ``settle`` later is handed over with the measured joints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ['StageWalk']


@dataclass
class StageWalk:
    setpoints: list[np.ndarray]
    approach: np.ndarray                 # via-point offset before each set-point
    tolerance: np.ndarray                # per joint [m, rad]
    settle: float = 0.05                 # s after arrival before a frame may start
    samples: list[tuple[np.ndarray, Any]] = field(default_factory=list)   # (joints, data)

    def __post_init__(self):
        self._plan: list[tuple[np.ndarray, bool]] = []
        for q in self.setpoints:
            q = np.asarray(q, dtype=float)
            if np.any(self.approach):
                self._plan.append((q - self.approach, False))
            self._plan.append((q, True))
        self._i = 0
        self._arrived: float | None = None
        self._q: np.ndarray | None = None

    @property
    def done(self) -> bool:
        return self._i >= len(self._plan)

    @property
    def progress(self) -> tuple[int, int]:
        return len(self.samples), len(self.setpoints)

    @property
    def arrived(self) -> bool:
        """At a set-point where a frame is to be taken, waiting for one."""
        return self._arrived is not None

    def setpoint(self) -> np.ndarray | None:
        return None if self.done else self._plan[self._i][0]

    def joints(self, q: np.ndarray, qd: np.ndarray, t: float) -> None:
        """Feed /joint_states; a via-point is passed as soon as it is reached."""
        if self.done:
            return
        target, grab = self._plan[self._i]
        still = qd is None or len(qd) != len(q) or np.all(np.abs(qd) < self.tolerance * 20)
        if np.all(np.abs(q - target) <= self.tolerance) and still:
            if not grab:
                self._i += 1
                return
            if self._arrived is None:
                self._arrived, self._q = t, np.array(q, dtype=float)
        elif self._arrived is not None and not np.all(np.abs(q - target) <= self.tolerance):
            self._arrived = None

    def frame(self, frame_start: float, data) -> bool:
        """Offer a frame (its scan start time, ROS s); True when it was taken."""
        q = self._q
        if self.done or self._arrived is None or q is None or \
                frame_start < self._arrived + self.settle:
            return False
        self.samples.append((q, data))
        self._i += 1
        self._arrived = None
        return True


class SetpointRamp:
    """A position set-point moved toward a target at ``speed`` [m/s, over j1–j3], so that the
    trackers follow the motion, then held there; ``step(target, now)`` gives the set-point to
    send (an interval longer than ``max_dt`` counts as ``max_dt``: no jump after a stall)."""

    def __init__(self, start: np.ndarray, speed: float, now: float, max_dt: float = 0.2):
        self.setpoint = np.array(start, dtype=float)
        self.speed, self.max_dt, self._t = speed, max_dt, now

    def step(self, target: np.ndarray, now: float) -> np.ndarray:
        dt = min(max(now - self._t, 0.0), self.max_dt)
        self._t = now
        d = np.asarray(target, dtype=float) - self.setpoint
        dist = float(np.linalg.norm(d[:3]))
        step = self.speed * dt
        self.setpoint = self.setpoint + d * (step / dist) if dist > step else \
            np.array(target, dtype=float)
        return self.setpoint.copy()
