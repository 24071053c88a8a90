"""Focus laws (ROS-free): one class per law, each a ``start``/``update`` pair on samples.

A sample is (commanded working distance, sharpness) of a frame scanned at that working
distance. ``update`` returns what to do next: scan at another working distance (or focus
step), or stop with a result or a failure. Laws do not know about lens hysteresis, limits or
time-outs: ``autofocus_node.job.FocusJob`` wraps every law with those.

- ``ServoLaw`` — Marturi et al. (visual-servoing autofocus): F_{k+1} = F_k + Ψ + Γ on focus
  steps, Ψ = α (s₀/s)² sign(ṡ), secondary task Γ = (Δs/ΔW) L_W⁻¹ with L_W = −W (W in mm),
  stopping when Γ < −0.01 past a bracketed maximum; execution phase from the κ rule with α×5.
  Ours on top: α is multiplied by ``reversal_gain`` at every reversal of direction (1: the
  paper's law).
- ``AdamLaw`` — Algorithm 1 of the calibration paper: backward-difference gradient and Adam
  moments on the working distance; also the continuous tracking law.
- ``SearchLaw`` — the iterative coarse-to-fine baseline: sweeps of 100, 20 and 1 focus steps.
- ``ModelLaw`` — ours: predicts the peak from a Lorentzian model of the sharpness curve
  (1/s is a parabola in W near focus) fitted to the samples, jumps there, and refines with
  the same fit on the samples around the best one.
- ``PairLaw`` — ours: the in-focus WD from the power spectra of pairs of frames
  (``autofocus_node.pair``, after MAPFoSt's idea), the model law's coarse stage far away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autofocus_node.pair import PairOptics, calibrated_focus, estimate_from_spectra, power_spectrum
from sem_core.optics import FocusStepScale

__all__ = [
    'LAWS',
    'AdamLaw',
    'Decision',
    'FocusContext',
    'FocusLaw',
    'ModelLaw',
    'PairLaw',
    'Sample',
    'SearchLaw',
    'ServoLaw',
    'bracketed',
    'from_below',
    'parabola_peak',
    'tracking_peak',
]


@dataclass(frozen=True)
class FocusContext:
    dof: float                       # depth of field at this magnification [m]
    wd_min: float
    wd_max: float
    scale: FocusStepScale = field(default_factory=FocusStepScale)
    pixel_size: float = math.nan     # [m] (the pair law's spectra)
    semi_angle: float = math.nan     # beam semi-angle θ [rad]


@dataclass(frozen=True)
class Sample:
    wd: float          # commanded working distance of the frame [m]
    s: float           # its sharpness
    step: float | None = None
    image: np.ndarray | None = field(default=None, compare=False, repr=False)  # for 'pair'


@dataclass(frozen=True)
class Decision:
    wd: float | None = None           # next working distance to scan at
    step: int | None = None           # … or next focus step (then wd is its WD)
    result: float | None = None       # converged: in-focus working distance
    failure: str | None = None
    below: bool = False               # scan at wd approached from below (the job commands
    #                                   a lower WD first where the move would not be)

    @staticmethod
    def at_step(step: int, scale: FocusStepScale) -> Decision:
        return Decision(wd=scale.wd(step), step=int(step))


def from_below(rise: float, margin: float, was: bool) -> bool:
    """A move of ``rise`` [m] leaves the objective lens on the upper side of its play: up by
    at least ``margin``, or up (by any amount) from a position that already was (the lens
    then moves with the command). The rule of the job's final approach and of the pair law's
    pairs."""
    return rise >= margin - 1e-9 or (rise >= 0.0 and was)


def bracketed(samples: list[Sample], prominence: float) -> int | None:
    """Index of the best sample if lower samples lie on both sides of it in working distance,
    each at least ``prominence`` (relative) below it; None otherwise."""
    if len(samples) < 3:
        return None
    k = max(range(len(samples)), key=lambda i: samples[i].s)
    best = samples[k]
    below = [x.s for x in samples if x.wd < best.wd]
    above = [x.s for x in samples if x.wd > best.wd]
    if not below or not above:
        return None
    if best.s <= 0 or min(below) > best.s * (1 - prominence) or \
            min(above) > best.s * (1 - prominence):
        return None
    return k


def parabola_peak(samples: list[Sample], k: int, lorentz: bool = False) -> float:
    """Vertex through the best sample and its nearest neighbours on each side (in WD).

    ``lorentz``: fit 1/s instead of s (a Lorentzian peak s = a/(1 + ((W − W*)/w)²) has 1/s
    a parabola in W). The result stays within the two neighbours.
    """
    best = samples[k]
    left = [x for x in samples if x.wd < best.wd]
    right = [x for x in samples if x.wd > best.wd]
    lo = max(left, key=lambda x: x.wd)
    hi = min(right, key=lambda x: x.wd)
    w = np.array([lo.wd, best.wd, hi.wd])
    y = np.array([lo.s, best.s, hi.s], dtype=float)
    if lorentz and np.all(y > 0):
        y = -1.0 / y
    x = w - best.wd
    a, b, _ = np.polyfit(x, y, 2)
    if a >= 0:
        return best.wd
    return float(np.clip(best.wd - b / (2 * a), lo.wd, hi.wd))


def tracking_peak(samples: list[Sample], n: int, dof: float) -> float | None:
    """Tracking's measured depth: the vertex of a least-squares parabola s(W) through the
    last ``n`` samples (the dither probes either side of the focus, Adam's steps between them
    give the third abscissa). ~20× less noisy than ξ for a still object (its error is the
    sharpness noise, not Adam's steps), but it lags a moving one by about n/2 samples. None
    when there are fewer than three samples or they do not show a peak (no downward
    curvature, or a vertex more than one DOF beyond them)."""
    recent = samples[-n:]
    if len(recent) < 3:
        return None
    w = np.array([x.wd for x in recent])
    y = np.array([x.s for x in recent], dtype=float)
    if w.max() - w.min() <= 0 or not np.all(np.isfinite(y)):
        return None
    x = (w - w.mean()) / dof                     # conditioned abscissa
    a, b, _ = np.polyfit(x, y, 2)
    if not a < -1e-3 * float(np.max(np.abs(y))):     # a peak of about a DOF, not a rounding
        return None
    peak = float(w.mean() - b / (2 * a) * dof)
    if not (w.min() - dof <= peak <= w.max() + dof):
        return None
    return peak


class FocusLaw:
    name = 'law'
    uses_steps = False
    uses_images = False              # its samples must carry the frame (the ROI)

    def __init__(self, ctx: FocusContext):
        self.ctx = ctx
        self.samples: list[Sample] = []

    def start(self, first: Sample) -> Decision:
        raise NotImplementedError

    def update(self, sample: Sample) -> Decision:
        raise NotImplementedError


class ServoLaw(FocusLaw):
    name = 'servo'
    uses_steps = True

    def __init__(self, ctx: FocusContext, alpha: float = 20.0, threshold: float = -0.01,
                 prominence: float = 0.03, max_frames: int = 200,
                 start_step: int | None = None, bracket: int = 3, s0: float | None = None,
                 reversal_gain: float = 0.5):
        """``reversal_gain``: α is multiplied by it whenever the direction reverses. The
        paper's cost (s₀/s)² shrinks the step to about one focus step at focus on an
        instrument whose sharpness rises ~17× from far to focus (its Table I's α); where it
        rises less (a noisy frame, a flat sample, a start already near focus) the paper's
        law crosses the peak back and forth with steps of α (s₀/s_max)² and never stops
        (200 frames on an independent column rising 2×, from ±3 and ±5 DOF). Halving at
        each reversal makes it a bracketing search there and leaves the approach untouched;
        1 is the paper's law unchanged."""
        super().__init__(ctx)
        self.alpha = alpha
        self.reversal_gain = reversal_gain
        self.bracket = bracket
        self.threshold = threshold
        self.prominence = prominence
        self.max_frames = max_frames
        self.start_step = start_step       # execution phase: start from the κ-rule step
        self.s0: float | None = s0
        self.direction = 1.0               # +1: increasing steps (decreasing WD)
        self.gamma = 0.0
        self.steps: list[int] = []         # commanded steps, in order (for the κ rule)

    def _go(self, step: float) -> Decision:
        f = int(round(np.clip(step, 0, self.ctx.scale.steps)))
        self.steps.append(f)
        return Decision.at_step(f, self.ctx.scale)

    def start(self, first: Sample) -> Decision:
        self.samples = [first]
        f0 = self.ctx.scale.step(first.wd)
        if self.start_step is not None:
            self.steps.append(int(round(f0)))
            self.samples = []               # the first sample is taken at the start step
            return self._go(self.start_step)
        self.s0 = first.s
        self.steps.append(int(round(f0)))
        return self._go(f0 + self.alpha * self.direction)

    def update(self, sample: Sample) -> Decision:
        if not self.samples:                # first frame at the execution-phase start step
            if self.s0 is None:
                self.s0 = sample.s
            self.samples = [sample]
            return self._go(self.ctx.scale.step(sample.wd) + self.alpha * self.direction)
        prev = self.samples[-1]
        self.samples.append(sample)
        f_prev, f = self.ctx.scale.step(prev.wd), self.ctx.scale.step(sample.wd)
        ds = sample.s - prev.s
        if f != f_prev and ds != 0:
            direction = math.copysign(1.0, ds / (f - f_prev))
            if direction != self.direction and len(self.samples) > 2:
                self.alpha *= self.reversal_gain
            self.direction = direction
        dw_mm = abs(sample.wd - prev.wd) * 1e3
        w_mm = sample.wd * 1e3
        # Γ = (∂s/∂W) L_W⁻¹, L_W = −W, along the direction of motion: > 0 while the sharpness
        # rises on the way, < 0 once past the maximum.
        self.gamma = (ds / dw_mm) / w_mm if dw_mm > 0 else 0.0
        k = bracketed(self.samples, self.prominence)
        if self.gamma < self.threshold and k is not None and self._tight(k):
            return Decision(result=parabola_peak(self.samples, k))
        if len(self.samples) >= self.max_frames:
            return Decision(failure=f'no sharpness peak found in {self.max_frames} frames')
        s0 = self.s0 if self.s0 is not None else sample.s
        psi = self.alpha * (s0 / sample.s) ** 2 * self.direction if sample.s > 0 else 0.0
        move = psi + self.gamma
        if abs(move) < 1.0:
            move = math.copysign(1.0, move if move != 0 else self.direction)
        return self._go(f + move)

    def _tight(self, k: int) -> bool:
        """The maximum is bracketed by samples within ``bracket`` focus steps of it (else the
        law goes on, with the small steps it takes near focus)."""
        f = [self.ctx.scale.step(x.wd) for x in self.samples]
        fb = f[k]
        below = [abs(x - fb) for x in f if x < fb]
        above = [abs(x - fb) for x in f if x > fb]
        return bool(below and above and min(below) <= self.bracket and min(above) <= self.bracket)

    def kappa_step(self) -> int | None:
        """The κ rule: the first commanded step after which the step difference stays within
        κ = 3 (F_b − F_{b−1}), F_b the best step found."""
        if len(self.steps) < 3 or not self.samples:
            return None
        best = max(self.samples, key=lambda x: x.s)
        fb = int(round(self.ctx.scale.step(best.wd)))
        if fb not in self.steps:
            return None
        ib = self.steps.index(fb)
        kappa = 3 * abs(self.steps[ib] - self.steps[ib - 1]) if ib > 0 else 3
        for i in range(1, len(self.steps)):
            if abs(self.steps[i] - self.steps[i - 1]) <= kappa:
                return self.steps[i - 1]
        return None


class AdamLaw(FocusLaw):
    """Algorithm 1: ξ ← ξ + α m / (√v + ε) with Adam moments of the backward difference.

    With ``dither`` > 0 (our tracking variant) the frames are taken alternately at ξ + dither
    and ξ − dither, so that the backward difference always has a baseline of about twice the
    dither (a central difference around ξ) instead of Adam's own, often tiny, last step; ξ,
    the in-focus estimate, stays within the dither of the focus. With ``dither`` = 0 it is the
    paper's algorithm unchanged.
    """

    name = 'adam'

    def __init__(self, ctx: FocusContext, alpha: float = 1e-5, beta1: float = 0.6,
                 beta2: float = 0.6, delta: float = 1e-5, eps: float = 1e-8,
                 prominence: float = 0.03, window: int = 8, max_frames: int = 1000,
                 converge: bool = True, dither: float = 0.0):
        super().__init__(ctx)
        self.alpha, self.beta1, self.beta2 = alpha, beta1, beta2
        self.delta, self.eps, self.dither = delta, eps, dither
        self.prominence, self.window, self.max_frames = prominence, window, max_frames
        self.converge = converge            # False: keep tracking (never stops)
        self.keep = 256                     # tracking: samples kept (the rest is history)
        self.m = self.v = 0.0
        self.xi = 0.0
        self.sign = 1.0

    def start(self, first: Sample) -> Decision:
        self.samples = [first]
        self.m = self.v = 0.0
        self.xi = first.wd
        if self.dither > 0:
            return Decision(wd=self.xi + self.dither)
        return Decision(wd=first.wd + self.delta)

    def update(self, sample: Sample) -> Decision:
        prev = self.samples[-1]
        self.samples.append(sample)
        if not self.converge and len(self.samples) > 2 * self.keep:
            del self.samples[:-self.keep]
        dxi = sample.wd - prev.wd
        g = (sample.s - prev.s) / dxi if dxi != 0 else 0.0
        self.m = self.beta1 * self.m + (1 - self.beta1) * g
        self.v = self.beta2 * self.v + (1 - self.beta2) * g * g
        step = self.alpha * self.m / (math.sqrt(self.v) + self.eps)
        if self.dither > 0:
            self.xi += step
            self.sign = -self.sign
            return Decision(wd=self.xi + self.sign * self.dither)
        if abs(step) < 0.1 * self.delta:      # keep a baseline for the next difference
            step = math.copysign(0.1 * self.delta, step if step != 0 else 1.0)
        if self.converge:
            recent = [x.wd for x in self.samples[-self.window:]]
            k = bracketed(self.samples, self.prominence)
            if (len(self.samples) > self.window and k is not None
                    and max(recent) - min(recent) < self.ctx.dof / 2):
                return Decision(result=parabola_peak(self.samples, k))
            if len(self.samples) >= self.max_frames:
                return Decision(failure=f'no sharpness peak found in {self.max_frames} frames')
        return Decision(wd=sample.wd + step)

    def recentre(self, peak: float, weight: float) -> None:
        """Tracking with dither: ξ moves ``weight`` of the way to ``peak``, the vertex of a
        parabola through the recent samples (``tracking_peak``), before the next probes.

        Without it the probes straddle Adam's ξ, which wanders by ~1 µm (its steps are
        normalised: ±α whatever the gradient), and the parabola's vertex follows them: over
        ±0.5 DOF the sharpness curve is no parabola, and the vertex moved 0.67 µm per µm of
        the samples' mean (20 tracking runs of the still sphere, ×4000). Pulled onto the
        vertex, the probes straddle the peak itself, where that bias vanishes: with a weight
        of 0.2 the 20-sample fit's scatter over 16 runs fell from 0.74 to 0.19 µm
        (``benchmarks/autofocus.py --only depth_fit``); 0.5 oscillates."""
        if self.dither > 0 and math.isfinite(peak) and weight > 0:
            self.xi += min(weight, 1.0) * (peak - self.xi)

    @property
    def estimate(self) -> float:
        """Tracking: the in-focus working distance (ξ; with no dither, the last WD)."""
        return self.xi if self.dither > 0 else self.samples[-1].wd


class SearchLaw(FocusLaw):
    """Sweeps of ``steps`` focus steps (coarse to fine) around the best of the previous one,
    each in increasing working distance; the best of the last sweep, refined by the vertex of
    the parabola through it and its neighbours, is the result (``refine``; without it, the
    best step itself: the papers' baseline, at most half a step off by its grid alone)."""

    name = 'search'
    uses_steps = True

    def __init__(self, ctx: FocusContext, steps: tuple[int, ...] = (100, 20, 1),
                 half_range: int = 500, prominence: float = 0.03, refine: bool = True):
        super().__init__(ctx)
        self.refine = refine             # False: the paper's search, the best step itself
        self.sizes = list(steps)
        self.half_range = half_range
        self.prominence = prominence
        self.stage = 0
        self.plan: list[int] = []
        self.stage_samples: list[Sample] = []

    def _plan(self, centre: float, half: float, size: int) -> list[int]:
        scale = self.ctx.scale
        lo_step = scale.step(self.ctx.wd_max)    # larger WD = smaller step
        hi_step = scale.step(self.ctx.wd_min)
        steps = np.arange(round(centre - half), round(centre + half) + 1, size)
        grid = [int(f) for f in steps if lo_step <= f <= hi_step]
        return sorted(grid, reverse=True)        # decreasing steps: increasing WD

    def start(self, first: Sample) -> Decision:
        self.samples = [first]
        centre = self.ctx.scale.step(first.wd)
        self.plan = self._plan(centre, self.half_range, self.sizes[0])
        if not self.plan:
            return Decision(failure='search range outside the working-distance limits')
        return Decision.at_step(self.plan.pop(0), self.ctx.scale)

    def update(self, sample: Sample) -> Decision:
        self.samples.append(sample)
        self.stage_samples.append(sample)
        if self.plan:
            return Decision.at_step(self.plan.pop(0), self.ctx.scale)
        k = bracketed(self.stage_samples, self.prominence if self.stage == 0 else 0.0)
        best = max(self.stage_samples, key=lambda x: x.s)
        if self.stage == 0 and k is None:
            return Decision(failure='no sharpness peak within the search range')
        self.stage += 1
        if self.stage >= len(self.sizes):
            if bracketed(self.samples, self.prominence) is None:
                return Decision(failure='no sharpness peak (flat image?)')
            # the best step, refined by the parabola through it and its neighbours: one step
            # is 10 µm at 9.6 mm but 35 µm at 12 mm on this scale, a third of a DOF there
            k = bracketed(self.stage_samples, 0.0) if self.refine else None
            return Decision(result=best.wd if k is None else
                            parabola_peak(self.stage_samples, k))
        centre = self.ctx.scale.step(best.wd)
        self.plan = self._plan(centre, self.sizes[self.stage - 1], self.sizes[self.stage])
        self.stage_samples = []
        return Decision.at_step(self.plan.pop(0), self.ctx.scale)


def lorentz_fit(w: np.ndarray, s: np.ndarray, dof: float, jump: float,
                widths=None, powers=(1.0, 1.5, 2.0, 3.0)) -> tuple[float, float]:
    """Peak W* of s = b + a / (1 + |(W − W*)/w|^p) fitted to the samples.

    Grid search over W* (within ``jump`` DOF of the samples), w and p, with b >= 0 and a > 0
    solved in closed form (least squares on relative errors). Returns (W*, residual).
    """
    x = (np.asarray(w, dtype=float) - w[int(np.argmax(s))]) / dof
    y = np.asarray(s, dtype=float)
    widths = np.geomspace(0.5, 30.0, 12) if widths is None else np.asarray(widths)
    powers = np.asarray(powers, dtype=float)
    wt = 1.0 / y ** 2

    def search(centres):
        d = (np.abs(x[None, None, None, :] - centres[:, None, None, None])
             / widths[None, :, None, None])
        g = 1.0 / (1.0 + d ** powers[None, None, :, None])          # (c, w, p, n)
        # weighted least squares of y ≈ b + a g
        sw, sg, sy = wt.sum(), (wt * g).sum(-1), (wt * y).sum()
        sgg, sgy = (wt * g * g).sum(-1), (wt * g * y).sum(-1)
        det = sw * sgg - sg * sg
        a = np.where(det > 1e-12, (sw * sgy - sg * sy) / np.where(det > 1e-12, det, 1), 0.0)
        b = np.where(det > 1e-12, (sy - a * sg) / sw, sy / sw)
        bad = (a <= 0) | (b < 0)
        b = np.where(b < 0, 0.0, b)
        a = np.where(bad & (b == 0), sgy / np.maximum(sgg, 1e-12), a)
        r = (wt * (y - b[..., None] - a[..., None] * g) ** 2).sum(-1)
        r = np.where(a > 0, r, np.inf)
        i = np.unravel_index(int(np.argmin(r)), r.shape)
        return centres[i[0]], float(r[i])

    lo, hi = x.min() - jump, x.max() + jump
    c, _ = search(np.arange(lo, hi + 0.5, 0.5))
    c, _ = search(np.arange(c - 0.5, c + 0.55, 0.05))
    c, res = search(np.arange(c - 0.05, c + 0.0505, 0.005))
    return float(w[int(np.argmax(s))] + c * dof), res


class ModelLaw(FocusLaw):
    """Ours: fit a model of the sharpness curve to the samples and scan where it peaks.

    Global stage: after two probes ``probe`` DOF above and below the start, every frame is
    taken at the peak W* of a generalised Lorentzian s = b + a / (1 + |(W − W*)/w|^p) fitted
    to all samples (no more than ``max_jump`` DOF beyond them), which fits simulated and,
    judging by the papers' figures, real sharpness curves from far tails to peak. Local
    stage, once the best sample has neighbours within ``local`` DOF on both sides: the
    estimate W* is refined from samples placed symmetrically ``refine`` DOF either side of
    it, by the vertex of a parabola in 1/s (a Lorentzian peak has 1/s a parabola in W)
    through the samples within 2.5 × ``refine`` DOF; it converges when a refit moves W* by
    at most ``tolerance`` DOF. Symmetric samples matter: over ±1 DOF no real sharpness curve
    is a parabola, and a fit through samples on one side of the peak is biased (on an
    independent column with a flat-topped curve, 9 of 40 runs ended beyond DOF/4 that way).
    """

    name = 'model'

    def __init__(self, ctx: FocusContext, probe: float = 8.0, max_jump: float = 40.0,
                 tolerance: float = 0.2, local: float = 4.0, prominence: float = 0.03,
                 max_frames: int = 30, refine: float = 1.0):
        super().__init__(ctx)
        self.probe, self.max_jump, self.tolerance = probe, max_jump, tolerance
        self.local, self.prominence, self.max_frames = local, prominence, max_frames
        self.refine = refine
        self.plan: list[float] = []
        self.centre: float | None = None        # local stage: the estimate being refined

    def _clip(self, wd: float) -> float:
        return float(np.clip(wd, self.ctx.wd_min, self.ctx.wd_max))

    def start(self, first: Sample) -> Decision:
        self.samples = [first]
        self.centre = None
        dof = self.ctx.dof
        self.plan = [self._clip(first.wd + self.probe * dof),
                     self._clip(first.wd - self.probe * dof)]
        return Decision(wd=self.plan.pop(0))

    def update(self, sample: Sample) -> Decision:
        self.samples.append(sample)
        if self.plan:
            return Decision(wd=self.plan.pop(0))
        if len(self.samples) >= self.max_frames:
            return Decision(failure=f'no sharpness peak found in {self.max_frames} frames')
        dof = self.ctx.dof
        w = np.array([x.wd for x in self.samples])
        s = np.array([x.s for x in self.samples])
        best = int(np.argmax(s))
        near = np.abs(w - w[best]) <= self.local * dof
        inside = (np.any(near & (w < w[best])) and np.any(near & (w > w[best]))
                  and bracketed(self.samples, self.prominence) is not None)
        if self.centre is None and inside and near.sum() >= 3:
            peak, _ = lorentz_fit(w[near], s[near], dof, 1.0)
            self.centre = float(peak)
        if self.centre is not None:
            return self._refine(w, s, self.centre)
        peak, _ = lorentz_fit(w, s, dof, self.max_jump)
        if np.min(np.abs(w - peak)) < 0.5 * dof:
            # The fit points at a sampled place. At an end of the sampled range (still
            # climbing) step on by two refinement steps; inside it, beside the best sample
            # (where the local stage wants its samples) on the side that has none near yet.
            order = np.argsort(w)
            if best in (order[0], order[-1]):
                sign = -1.0 if best == order[0] else 1.0
                peak = w[best] + sign * 2 * self.refine * dof
            else:
                above = np.any(near & (w > w[best]))
                peak = w[best] + (-1.0 if above else 1.0) * self.refine * dof
        return Decision(wd=self._clip(peak))

    def _refine(self, w: np.ndarray, s: np.ndarray, centre: float) -> Decision:
        h = self.refine * self.ctx.dof
        for _ in range(4):
            for x in (centre - h, centre + h):
                x = self._clip(x)
                if np.min(np.abs(w - x)) > 0.5 * h:
                    return Decision(wd=x)
            new = _local_vertex(w, s, centre, 2.5 * h)
            if new is None:
                # no downward curvature here: back to the best sample, with fresh probes
                new = float(w[int(np.argmax(s))])
            if abs(new - centre) <= self.tolerance * self.ctx.dof:
                return Decision(result=float(new))
            centre = self.centre = float(new)
        return Decision(wd=self._clip(centre))     # a sample at the estimate itself


def _local_vertex(w: np.ndarray, s: np.ndarray, centre: float, half: float) -> float | None:
    """Vertex of the least-squares parabola in −1/s through the samples within ``half`` of
    ``centre`` (None without three distinct WDs there or without a peak); kept within the
    samples' span."""
    sel = (np.abs(w - centre) <= half) & (s > 0)
    ws, ss = w[sel], s[sel]
    if len(np.unique(ws)) < 3:
        return None
    x = (ws - centre) / half
    a, b, _ = np.polyfit(x, -1.0 / ss, 2)
    if not a < 0:
        return None
    return float(np.clip(centre - b / (2 * a) * half, ws.min(), ws.max()))


class PairLaw(FocusLaw):
    """Ours: the in-focus working distance from pairs of frames (``autofocus_node.pair``).

    Lens hysteresis makes a frame's commanded WD differ from where the lens focuses by up to
    half its play, depending on the direction of the last move; two frames both approached
    from below (``Decision.below``: the job commands a WD ``margin`` lower just before, at no
    frame's cost, where the move itself would not be from below) are offset alike, so their
    estimate is as good as the spectra. A pair's estimate Ŵ is made for the nominal spot; a
    column whose spot variance per defocus² is κ times the nominal gives
    m − Ŵ = κ (m − W*) about the pair's midpoint m (``pair.calibrated_focus``), so a pair
    centred on focus is right whatever the spot. The law:

    1. probes ``probe`` DOF below the start, from below; the start frame and the probe give
       a first, rough estimate e₀ (the start's side of the play is unknown);
    2. a focus pair: two frames ``HALF`` DOF below and above the estimate, both from below;
       its estimate is W*, with κ fitted too once two focus pairs' midpoints lie apart;
    3. when that estimate lies within twice ``tolerance`` DOF of the pair's midpoint (a κ of
       1.7 then moves it by at most a tenth of a DOF), the result is the estimate (the job's
       check frame there, from below: five frames in all); otherwise another focus pair
       about it.

    A pair that carries no signal (both far out of focus, beyond the pair's range), or an
    estimate less certain than a DOF, hands the run over to the model law (``coarse``) with
    the samples so far; so do ``max_frames`` frames without agreement (a frame of several
    depths, which no one spot fits: give it an ROI on one).
    """

    name = 'pair'
    uses_images = True
    HALF = 0.75                      # a focus pair's frames below and above its centre [DOF]

    def __init__(self, ctx: FocusContext, probe: float = 3.0, tolerance: float = 0.125,
                 max_frames: int = 12, margin: float = 20e-6, coarse=None):
        super().__init__(ctx)
        self.probe, self.tolerance, self.max_frames = probe, tolerance, max_frames
        self.margin = margin
        self.coarse = coarse if coarse is not None else (lambda c: ModelLaw(c))
        self._reset([])

    def _reset(self, samples: list[Sample]) -> None:
        self.samples = samples
        self.delegate: FocusLaw | None = None
        self.up = [False] * len(samples)     # per sample: approached from below
        self.spectra: dict[int, tuple | None] = {}   # per sample index, computed once
        self.pairs: list[tuple[float, float, float]] = []   # focus pairs: (m, Ŵ, σ)
        self.kappa = 1.0
        self._below_next = False             # the frame asked for comes from below
        self._plan: list[float] = []

    def _clip(self, wd: float) -> float:
        return float(np.clip(wd, self.ctx.wd_min, self.ctx.wd_max))

    def _below(self, wd: float) -> Decision:
        self._below_next = True
        return Decision(wd=self._clip(wd), below=True)

    def start(self, first: Sample) -> Decision:
        self._reset([first])
        return self._below(first.wd - self.probe * self.ctx.dof)

    def _spectrum(self, k: int):
        if k not in self.spectra:
            image = self.samples[k].image
            try:
                self.spectra[k] = None if image is None else power_spectrum(image)
            except ValueError:                   # too small a frame
                self.spectra[k] = None
        return self.spectra[k]

    def _pair(self, i: int, j: int):
        """The estimate of samples i and j; None without a usable one."""
        si, sj = self._spectrum(i), self._spectrum(j)
        if si is None or sj is None or not (self.ctx.pixel_size > 0 and
                                            self.ctx.semi_angle > 0):
            return None
        a, b = self.samples[i], self.samples[j]
        try:
            est = estimate_from_spectra(sj, b.wd, si, a.wd,
                                        PairOptics(self.ctx.pixel_size, self.ctx.semi_angle))
        except ValueError:
            return None
        if est is None or not math.isfinite(est.wd) or est.wd_sigma > self.ctx.dof:
            return None
        return est

    def _hand_over(self) -> Decision:
        law = self.coarse(self.ctx)
        d = law.start(self.samples[0])
        for x in self.samples[1:]:
            if d.result is not None or d.failure is not None:
                break
            d = law.update(x)
        self.delegate = law
        return d

    def _focus_pair(self, centre: float) -> Decision:
        h = self.HALF * self.ctx.dof
        self._plan = [centre + h]
        return self._below(centre - h)

    def update(self, sample: Sample) -> Decision:
        if self.delegate is not None:
            return self.delegate.update(sample)
        self.samples.append(sample)
        self.up.append(self._below_next or
                       from_below(sample.wd - self.samples[-2].wd, self.margin, self.up[-1]))
        self._below_next = False
        if self._plan:                           # the focus pair's upper frame
            return self._below(self._plan.pop(0))
        n = len(self.samples)
        if n == 2:                               # the start and the probe: e₀
            est = self._pair(0, 1)
            if est is None:
                return self._hand_over()
            return self._focus_pair(est.wd)
        if not (self.up[-1] and self.up[-2]):
            return self._hand_over()
        est = self._pair(n - 2, n - 1)
        if est is None:
            return self._hand_over()
        mid = 0.5 * (self.samples[n - 2].wd + sample.wd)
        self.pairs.append((mid, est.wd, est.wd_sigma))
        fit = calibrated_focus(self.pairs, self.ctx.dof)
        if fit is not None:
            wd, self.kappa = fit
        else:
            wd = est.wd
        e = self._clip(wd)
        if abs(e - mid) <= 2.0 * self.tolerance * self.ctx.dof:
            return Decision(result=e)
        if n + 2 > self.max_frames:
            # not settling (a frame of several depths: no one spot fits both spectra)
            return self._hand_over()
        return self._focus_pair(e)


LAWS = {'servo': ServoLaw, 'adam': AdamLaw, 'search': SearchLaw, 'model': ModelLaw,
        'pair': PairLaw}
