"""Depth control from focus (ROS-free): bring a tracked object to the depth of field of another.

The autofocus paper's execution phase (Sec. III-B.2): the micro-part's depth is measured once
by autofocus in its ROI; the manipulator then lowers the cantilever along the optical axis
while focus tracking in the cantilever's ROI estimates its depth, and stops when the
cantilever reaches the part's depth of field. ``DepthApproach`` is that stopping rule with a
proportional approach speed: the speed along the beam (+ = deeper, towards a larger working
distance) is ``gain`` times what is left to the near edge of the part's depth of field, at most
``max_speed``, never backwards (the paper moves one way only, so lens and stage play are
crossed once), and the approach is over once the estimate is within ``tolerance`` of the
edge or beyond it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ['DepthApproach', 'approach_in_passes']


@dataclass
class DepthApproach:
    reference_depth: float     # in-focus working distance of the object to reach [m]
    dof: float                 # depth of field [m]
    gain: float = 0.5          # [1/s]
    max_speed: float = 5e-6    # [m/s]
    tolerance: float = 1e-6    # [m]

    def __post_init__(self):
        for name in ('reference_depth', 'dof', 'gain', 'max_speed', 'tolerance'):
            v = getattr(self, name)
            if not math.isfinite(v) or v <= 0:
                raise ValueError(f'{name} must be finite and > 0, got {v!r}')

    @property
    def target(self) -> float:
        """The near edge of the reference's depth of field [m]."""
        return self.reference_depth - self.dof / 2

    def left(self, estimate: float) -> float:
        """Distance still to go along the beam from the estimated depth [m] (< 0: beyond)."""
        return self.target - estimate

    def reached(self, estimate: float) -> bool:
        return self.left(estimate) < self.tolerance

    def speed(self, estimate: float) -> float:
        """Approach speed along the beam [m/s] for the estimated depth; 0 once reached or for
        a non-finite estimate (nothing is moved on a value that is not a measurement)."""
        if not math.isfinite(estimate) or self.reached(estimate):
            return 0.0
        return min(self.gain * self.left(estimate), self.max_speed)


def approach_in_passes(reference_depth: float, dof: float, still_depth, lower,
                       gain: float = 0.5, max_speed: float = 5e-6,
                       max_passes: int = 6) -> tuple[float, list[tuple[float, float]]]:
    """The whole approach, in passes: lowered while tracked, stopped, measured still.

    A moving estimate lags (the tracking's samples straddle the motion: ~10 µm at 5 µm/s on
    the simulated SEM), so the first pass runs at ``max_speed`` and stops DOF/2 short of the
    target; the next ones run at a fifth of it (a lag of ~1 µm) and stop within 1 µm.
    ``still_depth()`` measures the tracked object at rest [m]; ``lower(approach)`` drives by
    ``approach`` until it is reached, stops, and returns the last moving estimate [m].
    Returns the final still estimate and, per pass, (moving estimate, still estimate)."""
    est = still_depth()
    passes = []
    final = DepthApproach(reference_depth, dof)
    for n in range(max_passes):
        coarse = n == 0
        approach = DepthApproach(reference_depth, dof, gain=gain,
                                 max_speed=max_speed if coarse else max_speed / 5,
                                 tolerance=dof / 2 if coarse else final.tolerance)
        if approach.reached(est):
            if coarse:
                continue
            break
        moved = lower(approach)
        est = still_depth()
        passes.append((moved, est))
        if final.reached(est):
            break
    return est, passes
