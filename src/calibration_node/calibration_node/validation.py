"""Open-loop validation records (ROS-free): the object's drift during the sinusoidal rotation.

A ``ValidationRun`` collects, from the start of the motion, the object's image position
(tracking, converted to metres with the pixel size) and, in simulation, the true TCP position;
drift is the distance from the first sample (``calibration_node.report.write_validation``
plots the runs like Fig. 6 of the calibration paper).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ['ValidationRun']


@dataclass
class ValidationRun:
    name: str
    t0: float
    images: list[tuple[float, np.ndarray]] = field(default_factory=list)
    truths: list[tuple[float, np.ndarray]] = field(default_factory=list)
    lo: np.ndarray | None = None            # revolute joint extremes seen during the run
    hi: np.ndarray | None = None

    def joints(self, q: np.ndarray) -> None:
        r = np.asarray(q[3:], dtype=float)
        self.lo = r if self.lo is None else np.minimum(self.lo, r)
        self.hi = r if self.hi is None else np.maximum(self.hi, r)

    def revolute_span(self) -> float:
        """The largest peak-to-peak motion of a revolute joint during the run [rad]."""
        return 0.0 if self.lo is None else float(np.max(self.hi - self.lo))

    def image(self, t: float, xy: np.ndarray) -> None:
        if t >= self.t0:
            self.images.append((t, np.asarray(xy, dtype=float)))

    def truth(self, t: float, p: np.ndarray) -> None:
        if t >= self.t0:
            self.truths.append((t, np.asarray(p, dtype=float)))

    @staticmethod
    def _drift(samples) -> tuple[np.ndarray, np.ndarray]:
        if not samples:
            return np.zeros(0), np.zeros(0)
        t = np.array([s[0] for s in samples])
        x = np.array([s[1] for s in samples])
        return t, np.linalg.norm(x - x[0], axis=1)

    def truth_drift(self):
        return self._drift(self.truths)

    def image_drift(self):
        return self._drift(self.images)

    def max_error(self) -> float:
        """Largest drift [m]: the truth's where there is one, else the image's."""
        _, d = self.truth_drift() if self.truths else self.image_drift()
        return float(d.max()) if len(d) else math.nan

    def summary(self) -> str:
        _, d = self.truth_drift()
        ti, di = self.image_drift()
        parts = []
        if len(d):
            parts.append(f'true TCP drift max {d.max() * 1e6:.2f} µm, r.m.s. '
                         f'{np.sqrt(np.mean(d ** 2)) * 1e6:.2f} µm ({len(d)} poses)')
        if len(di):
            parts.append(f'image drift max {di.max() * 1e6:.2f} µm over {len(di)} tracked '
                         f'frames ({ti[-1] - ti[0]:.1f} s)')
        return '; '.join(parts) or 'no samples'
