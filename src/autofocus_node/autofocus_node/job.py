"""One autofocus run (ROS-free): a focus law inside the rules every law obeys.

- Commands stay within [wd_min, wd_max] and move at most ``max_step`` per frame.
- The result is approached from below (smaller working distance first, by at least
  ``approach_margin``), so the objective lens ends on the same side of its hysteresis
  however the law got there; one frame at the result checks it.
- ``converged`` only when the law found a bracketed peak; on failure, time-out or cancel the
  working distance goes back to where the run started and the status says why.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from autofocus_node.laws import Decision, FocusContext, FocusLaw, Sample

__all__ = ['Command', 'FocusJob']


@dataclass(frozen=True)
class Command:
    wd: float
    step: int | None = None


@dataclass
class FocusJob:
    law: FocusLaw
    ctx: FocusContext
    start_wd: float
    t_start: float
    timeout: float = 60.0
    max_step: float = 5e-3
    approach_margin: float = 20e-6
    status: str = 'running'
    phase: str = 'law'              # 'law', 'approach', 'return', 'done'
    frames: int = 0
    result: float | None = None
    last: float | None = None       # last commanded working distance
    history: list[Sample] = field(default_factory=list)
    _approach: list[float] = field(default_factory=list)

    @property
    def finished(self) -> bool:
        return self.phase == 'done'

    def begin(self, first: Sample) -> Command:
        self.history.append(first)
        self.frames = 1
        self.last = first.wd
        return self._follow(self.law.start(first))

    def on_sample(self, sample: Sample, t: float) -> Command | None:
        """Feed the sample of the frame at the last command; returns the next command (None:
        nothing more to scan; the run is finished)."""
        self.history.append(sample)
        self.frames += 1
        if self.phase == 'return':
            self.phase = 'done'
            return None
        if self.phase == 'approach':
            if self._approach:
                return self._send(self._approach.pop(0))
            self.status, self.phase = 'converged', 'done'
            return None
        if t - self.t_start > self.timeout:
            return self._fail(f'timeout after {self.timeout:g} s ({self.frames} frames)')
        return self._follow(self.law.update(sample))

    def cancel(self) -> Command:
        self.status = 'cancelled'
        return self._return()

    def _fail(self, reason: str) -> Command:
        self.status = f'failed: {reason}'
        return self._return()

    def _return(self) -> Command:
        self.phase = 'return'
        return self._send(self.start_wd, clip_step=False)

    def _follow(self, d: Decision) -> Command:
        if d.failure is not None:
            return self._fail(d.failure)
        if d.result is not None:
            target = min(max(d.result, self.ctx.wd_min), self.ctx.wd_max)
            self.result = target
            self.phase = 'approach'
            below = max(target - self.approach_margin, self.ctx.wd_min)
            self._approach = [target]
            if self.last is not None and self.last >= target:
                return self._send(below)
            return self._send(self._approach.pop(0))
        return self._send(d.wd, d.step)

    def _send(self, wd: float, step: int | None = None, clip_step: bool = True) -> Command:
        lo, hi = self.ctx.wd_min, self.ctx.wd_max
        target = min(max(wd, lo), hi)
        if clip_step and self.last is not None and abs(target - self.last) > self.max_step:
            target = self.last + (self.max_step if target > self.last else -self.max_step)
        if target != wd or (step is not None and abs(self.ctx.scale.wd(step) - target) > 0):
            step = None                      # limited: not the step the law asked for
        self.last = target
        return Command(target, step)
