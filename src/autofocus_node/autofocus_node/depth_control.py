"""Depth control from focus (ROS-free): bring a tracked object to the depth of field of another.

The autofocus paper's execution phase (Sec. III-B.2): the micro-part's depth is measured once
by autofocus in its ROI; the manipulator then lowers the cantilever along the optical axis
while focus tracking in the cantilever's ROI estimates its depth, and stops when the
cantilever reaches the part's depth of field. ``DepthApproach`` is that stopping rule with a
proportional approach speed: the speed along the beam (+ = deeper, towards a larger working
distance) is ``gain`` times what is left to the near edge of the part's depth of field, at most
``max_speed``, never backwards (the paper moves one way only, so lens and stage play are
crossed once), and the approach is over once the estimate is within ``tolerance`` of the
edge or beyond it. ``DepthControl`` is the whole approach in passes as a procedure that a node
(``depth_control``) or a simulation feeds with the tracking's depth fits and asks for the
speed to send at each tick, in the clock of the depth stamps (ROS time).
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

__all__ = ['DepthApproach', 'DepthControl', 'still_estimate']


def still_estimate(fits, settle: int) -> float:
    """The depth of a still tracked object: the median of the ``settle`` depth fits that come
    after the first ``settle`` (each fit spans 10 tracking samples; the median of their peaks
    scatters by a fraction of a µm, one autofocus run by a few µm); NaN before there are
    2 × ``settle``."""
    later = list(fits)[settle:2 * settle]
    return float(statistics.median(later)) if len(later) == settle else math.nan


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


class DepthControl:
    """The approach in passes: lowered while tracked, stopped, measured still, until the still
    estimate is within ``tolerance`` of the near edge of the reference's depth of field.

    A moving estimate lags (the tracking's samples straddle the motion: ~10 µm at 5 µm/s on
    the simulated SEM), so the first pass runs at ``max_speed`` and stops DOF/2 short of the
    target (skipped when the object is already that close); the next ones run at a fifth of it
    (a lag of ~1 µm). A still estimate is the median of ``settle`` depth fits taken after as
    many to settle (each fit spans 10 tracking samples; their median scatters by a fraction of
    a µm, one autofocus run by a few µm).

    ``depth(value, t)`` gives a depth fit stamped ``t`` [m, s]; ``speed(now)`` is the speed to
    send along the beam [m/s] (0 while measuring, done, or when the newest fit of a pass is
    more than ``stale`` s old: nothing moves on old data). ``phase``: ``measure``, ``lower``,
    ``done`` or ``failed``; ``failure`` says why (no depth fit for ``silence`` s, or not done
    within ``timeout`` s). ``passes``: per pass (moving estimate at its stop, still estimate).
    """

    def __init__(self, reference_depth: float, dof: float, gain: float = 0.5,
                 max_speed: float = 5e-6, tolerance: float = 1e-6, settle: int = 8,
                 stale: float = 1.5, silence: float = 30.0, timeout: float = 1800.0,
                 max_passes: int = 6):
        self.final = DepthApproach(reference_depth, dof, gain, max_speed, tolerance)
        for name, v in (('stale', stale), ('silence', silence), ('timeout', timeout)):
            if not math.isfinite(v) or v <= 0:
                raise ValueError(f'{name} must be finite and > 0, got {v!r}')
        if settle < 1 or max_passes < 1:
            raise ValueError(f'settle and max_passes must be at least 1, got {settle}, '
                             f'{max_passes}')
        self.settle, self.stale, self.silence, self.timeout = settle, stale, silence, timeout
        self.max_passes = max_passes
        self.phase = 'measure'
        self.failure = ''
        self.estimate = math.nan              # the newest still estimate [m]
        self.passes: list[tuple[float, float]] = []
        self.approach: DepthApproach | None = None     # the running pass
        self._tried = 0                        # passes started or skipped
        self._fits: list[tuple[float, float]] = []     # (t, depth) since the phase began
        self._moving = math.nan
        self._t0: float | None = None
        self._t_phase: float | None = None

    @property
    def done(self) -> bool:
        return self.phase in ('done', 'failed')

    @property
    def target(self) -> float:
        return self.final.target

    def depth(self, value: float, t: float) -> None:
        if math.isfinite(value) and math.isfinite(t) and not self.done:
            self._fits.append((t, float(value)))

    def cancel(self, reason: str = 'cancelled') -> None:
        if not self.done:
            self.phase, self.failure = 'failed', reason

    def speed(self, now: float) -> float:
        if self.done:
            return 0.0
        if self._t0 is None:
            self._t0 = self._t_phase = now
        if now - self._t0 > self.timeout:
            self.cancel(f'not done within {self.timeout:.0f} s (still estimate '
                        f'{self.estimate * 1e3:.4f} mm, target {self.target * 1e3:.4f} mm)')
            return 0.0
        newest = self._fits[-1][0] if self._fits else self._t_phase
        assert newest is not None
        if now - newest > self.silence:
            self.cancel(f'no depth fit for {now - newest:.1f} s (is tracking on?)')
            return 0.0
        if self.phase == 'measure':
            still = still_estimate([d for _, d in self._fits], self.settle)
            if math.isfinite(still):
                self._measured(still, now)
            return 0.0
        assert self.approach is not None
        if not self._fits or now - self._fits[-1][0] > self.stale:
            return 0.0
        est = self._fits[-1][1]
        if self.approach.reached(est):
            self._moving = est
            self._begin('measure', now)
            return 0.0
        return self.approach.speed(est)

    def _begin(self, phase: str, now: float) -> None:
        self.phase, self._t_phase, self._fits = phase, now, []

    def _measured(self, still: float, now: float) -> None:
        self.estimate = still
        if math.isfinite(self._moving):
            self.passes.append((self._moving, still))
            self._moving = math.nan
            if self.final.reached(still):
                self.phase = 'done'
                return
        f = self.final
        while self._tried < self.max_passes:
            coarse = self._tried == 0
            self._tried += 1
            approach = DepthApproach(f.reference_depth, f.dof, gain=f.gain,
                                     max_speed=f.max_speed if coarse else f.max_speed / 5,
                                     tolerance=f.dof / 2 if coarse else f.tolerance)
            if approach.reached(still):
                if coarse:
                    continue
                break
            self.approach = approach
            self._begin('lower', now)
            return
        if self.final.reached(still):
            self.phase = 'done'
        else:
            self.cancel(f'still {self.final.left(still) * 1e6:.1f} µm short of the target after '
                        f'{len(self.passes)} passes')
