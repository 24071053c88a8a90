"""Auto-stigmation (ROS-free): both stigmators and the focus from pairs of frames.

The pair estimate (``autofocus_node.pair``) measures the column's residual astigmatism
a = (a₀, a₁) — the column's own plus the stigmators, in metres of focal difference, the axes
of ``/sem/stigmator_cmd`` — and the in-focus working distance W* from two frames of the same
region at two working distances. ``StigmationJob`` runs, from near focus:

1. pair 1: the start frame and one ``2·half`` DOF and 1.5 ``approach_margin`` below it; the
   stigmators go to s₁ = s₀ − â₁. Its W₁ is rough (the start frame's side of the lens play
   is unknown, and the estimate falls short of a distant focus: 8-17 % of the distance), and
   its lower frame lies far from focus, where the astigmatism reads short (59-72 % of it on
   tests/test_stigmation.py's column);
2. pair 2 at s₁: ``half`` DOF below and above W₁, both approached from below (a frame a
   margin lower first where the move up would be shorter than ``approach_margin``). Its
   midpoint is near focus, so W₂ is unbiased and on the side of the play the job ends on;
   the stigmators go to s₂ = s₁ − â₂;
3. checks at sₖ (k ≥ 2): a frame ``2·half`` DOF (and at least a margin) below W₂, then W₂
   from below. That pair measures the astigmatism left: within ``tolerance`` DOF, the job
   has converged, the lens at W₂ with the stigmators at sₖ; otherwise the stigmators go to
   sₖ₊₁ = sₖ − âₖ / g and another check follows, up to ``max_pairs`` pairs. g is the
   estimate's gain, measured by the secant of the last two pairs at different stigmators
   from pair 2 on (âₖ = âₖ₋₁ + g (sₖ − sₖ₋₁): a column whose spot grows faster with defocus
   than the nominal reads every astigmatism larger); 1 until then.

Every command stays within the working-distance limits, moves at most ``max_step`` and keeps
each stigmator within ±``limit`` (a correction beyond it fails the job, naming it); a pair
without an estimate (too far from focus, too little texture) fails the job with the reason,
and on failure or cancel the working distance and the stigmators go back to where the job
started.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autofocus_node.job import Command, FrameJob
from autofocus_node.laws import FocusContext, Sample, from_below
from autofocus_node.pair import PairEstimate, PairOptics, estimate_pair

__all__ = ['StigmationJob']

RANGE = 6.0                # a pair's W* farther than this from its midpoint [DOF]: no estimate


@dataclass
class StigmationJob(FrameJob):
    ctx: FocusContext
    start_wd: float
    start_stigmator: tuple[float, float]
    t_start: float
    half: float = 1.0               # a pair's frames lie ±half DOF about its centre
    limit: float = 50e-6            # each stigmator within ±limit [m]
    tolerance: float = 0.1          # residual astigmatism a check accepts [DOF]
    max_pairs: int = 4
    approach_margin: float = 20e-6
    max_step: float = 5e-3
    status: str = 'running'
    phase: str = 'pair'             # 'pair' (1 and 2), 'check', 'return', 'done'
    frames: int = 0
    pairs: int = 0                  # pair estimates made
    result: float | None = None     # the final working distance [m]
    stigmator: tuple[float, float] = (0.0, 0.0)    # commanded now [m]
    estimate: tuple[float, float] = (math.nan, math.nan)   # the last pair's â [m]
    residual_sigma: float = math.nan    # the last estimate's standard deviation [m]
    gain: float = 1.0
    last: float | None = None       # last commanded working distance
    history: list[Sample] = field(default_factory=list)
    _pair: list[Sample] = field(default_factory=list)
    _plan: list[tuple[Command, bool]] = field(default_factory=list)   # (command, a member)
    _member: bool = False           # the frame at the last command belongs to the pair
    _estimates: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)   # (â, s)
    _rose: bool = False             # the last command left the lens on its upper side

    def __post_init__(self) -> None:
        if not (self.half > 0 and self.limit > 0 and self.tolerance > 0
                and self.max_pairs >= 3
                and self.approach_margin >= 0 and self.max_step > 0):
            raise ValueError('stigmation needs half, limit, tolerance and max_step > 0, '
                             'max_pairs >= 3 and approach_margin >= 0')
        self.stigmator = (float(self.start_stigmator[0]), float(self.start_stigmator[1]))
        if not all(math.isfinite(v) and abs(v) <= self.limit for v in self.stigmator):
            raise ValueError(f'the stigmators at the start, {list(self.stigmator)} m, are not '
                             f'finite values within ±{self.limit} m')

    # -- the job's steps -----------------------------------------------------------------

    def begin(self, first: Sample) -> Command | None:
        self._first(first)
        self._pair, self._member = [first], True
        below = 2.0 * self.half * self.ctx.dof + 1.5 * self.approach_margin
        return self._send(Command(first.wd - below, None, self.stigmator))

    def on_sample(self, sample: Sample, t: float) -> Command | None:
        """The sample of the frame at the last command; the next command (None: finished)."""
        self.history.append(sample)
        self.frames += 1
        if self.phase == 'return':
            self.phase = 'done'
            return None
        if self._member:
            self._pair.append(sample)
        if self._plan:
            cmd, self._member = self._plan.pop(0)
            return self._send(cmd)
        return self._estimate()

    def cancel(self) -> Command:
        self.status = 'cancelled'
        return self._return()

    # -- internals -----------------------------------------------------------------------

    def _estimate(self) -> Command | None:
        a, b = self._pair[-2], self._pair[-1]
        self._pair = []
        dof = self.ctx.dof
        optics = PairOptics(self.ctx.pixel_size, self.ctx.semi_angle)
        where = f'{a.wd * 1e3:.4f} and {b.wd * 1e3:.4f} mm'
        try:
            est = estimate_pair(b.image, b.wd, a.image, a.wd, optics) \
                if a.image is not None and b.image is not None else None
        except ValueError as exc:
            return self._fail(f'no pair estimate from the frames at {where}: {exc}')
        mid = 0.5 * (a.wd + b.wd)
        if est is None or not _finite(est) or abs(est.wd - mid) > RANGE * dof:
            return self._fail(f'no astigmatism estimate from the frames at {where}: too far '
                              'from focus or too little texture in the ROI (run '
                              'autofocus/run first, or choose an ROI on a textured region)')
        self.pairs += 1
        a_hat = np.array(est.astigmatism)
        a_sig = np.array(est.astigmatism_sigma)
        stig = np.array(self.stigmator)
        if self.pairs >= 3:                          # the secant of two pairs from pair 2 on
            prev_a, prev_s = self._estimates[-1]
            delta = stig - prev_s
            dd = float(delta @ delta)
            if dd > 0:
                g = float((a_hat - prev_a) @ delta) / dd
                if 0.3 <= g <= 3.0:
                    self.gain = g
        self._estimates.append((a_hat, stig))
        self.estimate = (float(a_hat[0]), float(a_hat[1]))
        self.residual_sigma = float(np.linalg.norm(a_sig))
        if self.phase == 'check' and float(np.linalg.norm(a_hat)) <= self.tolerance * dof:
            self.status, self.phase = 'converged', 'done'
            return None
        target = stig - a_hat / self.gain
        if np.any(np.abs(target) > self.limit):
            return self._fail(f'the correction needs the stigmators at [{target[0] * 1e6:.3f}, '
                              f'{target[1] * 1e6:.3f}] µm, beyond ±stigmator_limit '
                              f'{self.limit * 1e6:.3f} µm')
        if self.pairs >= self.max_pairs:
            return self._fail(f'the stigmators did not settle in {self.pairs} pairs: the last '
                              f'estimate [{a_hat[0] * 1e6:.3f}, {a_hat[1] * 1e6:.3f}] '
                              f'± {self.residual_sigma * 1e6:.3f} µm (tolerance '
                              f'{self.tolerance * dof * 1e6:.3f} µm)')
        self.stigmator = (float(target[0]), float(target[1]))
        h = self.half * dof
        if self.pairs == 1:
            # pair 2 about W₁, both frames from below
            return self._approach([est.wd - h, est.wd + h], self.stigmator)
        if self.pairs == 2:
            self.result = float(np.clip(est.wd, self.ctx.wd_min, self.ctx.wd_max))
        # a check at the new stigmators: a frame below W₂, then W₂ from below
        self.phase = 'check'
        w = self.result if self.result is not None else est.wd
        below = w - max(2.0 * h, self.approach_margin)
        self._plan = [(Command(w, None, self.stigmator), True)]
        self._member = True
        return self._send(Command(below, None, self.stigmator))

    def _approach(self, wds: list[float], stig: tuple[float, float]) -> Command:
        """The pair's frames through ``wds`` in rising order, the first reached from below (a
        frame ``approach_margin`` lower first where the move up would be shorter)."""
        plan = [(Command(w, None, stig), True) for w in wds]
        if self.last is None or not from_below(wds[0] - self.last, self.approach_margin,
                                               self._rose):
            plan.insert(0, (Command(wds[0] - self.approach_margin, None, stig), False))
        (cmd, self._member), self._plan = plan[0], plan[1:]
        return self._send(cmd)

    def _fail(self, reason: str) -> Command:
        self.status = f'failed: {reason}'
        return self._return()

    def _return(self) -> Command:
        self.phase = 'return'
        self._plan, self._member = [], False
        self.stigmator = (float(self.start_stigmator[0]), float(self.start_stigmator[1]))
        return self._send(Command(self.start_wd, None, self.stigmator), limited=False)

    def _send(self, cmd: Command, limited: bool = True) -> Command:
        lo, hi = self.ctx.wd_min, self.ctx.wd_max
        if limited and not lo <= cmd.wd <= hi:
            return self._fail(f'the plan needs the working distance {cmd.wd * 1e3:.4f} mm, '
                              f'outside [{lo * 1e3:.4f}, {hi * 1e3:.4f}] mm')
        if limited and self.last is not None and abs(cmd.wd - self.last) > self.max_step:
            return self._fail(f'the plan needs a move of {abs(cmd.wd - self.last) * 1e6:.1f} '
                              f'µm, more than max_wd_step {self.max_step * 1e6:.1f} µm')
        if self.last is not None:
            self._rose = from_below(cmd.wd - self.last, self.approach_margin, self._rose)
        self.last = cmd.wd
        return cmd


def _finite(est: PairEstimate) -> bool:
    return all(math.isfinite(v) for v in (est.wd, est.wd_sigma, *est.astigmatism,
                                          *est.astigmatism_sigma))
