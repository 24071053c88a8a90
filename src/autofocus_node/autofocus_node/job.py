"""One autofocus run (ROS-free): a focus law inside the rules every law obeys.

- Commands stay within [wd_min, wd_max] and move at most ``max_step`` per frame.
- The result is approached from below (smaller working distance first, by at least
  ``approach_margin``), so the objective lens ends on the same side of its hysteresis
  however the law got there; one frame at the result checks it. The lower WD is commanded
  just before the result (``Command.via``), so the approach costs no frame of its own; a law
  asks the same for any frame (``Decision.below``).
- ``converged`` only when the law found a bracketed peak; on failure, time-out or cancel the
  working distance goes back to where the run started and the status says why.

Every job ends, whatever the instrument does (``CommandGate``, ``RunLimits``): a frame counts
for a command when its ``sem/state`` shows the commanded WD, or when it was scanned after the
command reached the instrument and shows a WD within the tolerance of it (the instrument's
own rounding; the law then works on the WD the state reports); frames that show another WD
although scanned after the command mean the instrument did not apply it, a failure after a
few; and a time-out (from the call) and a frame budget are checked on every frame that
arrives and between frames.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field

from autofocus_node.laws import Decision, FocusContext, FocusLaw, Sample, from_below

__all__ = ['Admit', 'Command', 'CommandGate', 'FocusJob', 'FrameJob', 'RunLimits']


class Admit(enum.Enum):
    """What a frame is to the job that commanded the WD."""

    SAMPLE = 'sample'       # scanned at the command: a sample at its reported WD
    WAIT = 'wait'           # scanned before the command could apply: skip it
    REFUSED = 'refused'     # the instrument did not apply the command: the job fails


class CommandGate:
    """Decides which frames were scanned at the last working-distance command.

    ``sent`` records the command and when it was sent (ROS time); ``admit`` takes each frame's
    reported WD (and focus step) and the time its scan started (its mid-frame stamp minus
    half a frame period). A frame whose state shows the command exactly (WD, or the step when
    a step was commanded) is a sample at once. A frame that started before the command was
    sent was scanned at the old setting: ``WAIT``. A later frame is a sample when its WD is
    within ``tolerance`` of the command (an instrument that rounds the WD to its own
    resolution, or maps focus steps slightly differently), else it counts as a frame that
    ignored the command; once ``patience`` of those came and the command is ``patience_s``
    old (ROS time): ``REFUSED`` with ``reason``. Both, because "scanned after the command"
    is judged on clocks that disagree a little: on simulated time at a real-time factor of
    10 with 12 ms frames, /clock's steps and a frame in flight made three such frames of a
    command the camera did apply a moment later. A command sent at ROS time 0 (before the
    first ``/clock``) counts as sent at the first time read after it.
    """

    def __init__(self, tolerance: float, patience: int = 3, patience_s: float = 0.5,
                 stigmator_tolerance: float = 1e-9):
        if not (tolerance >= 0 and patience >= 1 and patience_s >= 0
                and stigmator_tolerance >= 0):
            raise ValueError('the command gate needs tolerance >= 0, patience >= 1, '
                             'patience_s >= 0 and stigmator_tolerance >= 0')
        self.tolerance, self.patience = tolerance, patience
        self.stigmator_tolerance = stigmator_tolerance
        self.patience_s = patience_s
        self.command: Command | None = None
        self.t_sent = -math.inf
        self.ignored = 0                 # frames since the command that show another WD
        self.reason = ''
        self.resends = 0                 # times the pending command was sent again

    def sent(self, cmd: Command, t: float) -> None:
        self.command, self.t_sent, self.ignored, self.reason = cmd, t, 0, ''
        self.resends = 0

    def resend(self, t: float) -> None:
        """The pending command was sent again at ``t`` (after a ``REFUSED``): judged anew."""
        self.t_sent, self.ignored, self.reason = t, 0, ''
        self.resends += 1

    def clear(self) -> None:
        self.command, self.ignored, self.reason = None, 0, ''

    def admit(self, wd: float, step: float | None, start: float,
              now: float | None = None,
              stigmator: tuple[float, float] | None = None) -> Admit:
        """``start``: when the frame's scan started; ``now``: ROS time (default ``start``);
        ``stigmator``: the frame's two stigmator values (a command with stigmators counts
        only for a frame that shows them, within ``stigmator_tolerance``)."""
        cmd = self.command
        if cmd is None:
            return Admit.SAMPLE
        if self.t_sent <= 0.0 < (start if now is None else now):
            self.t_sent = start if now is None else now   # sent before the clock started
        stig_ok = cmd.stigmator is None or (
            stigmator is not None and all(
                abs(float(v) - c) <= self.stigmator_tolerance
                for v, c in zip(stigmator, cmd.stigmator, strict=True)))
        exact = abs(wd - cmd.wd) <= 1e-12 or (
            cmd.step is not None and step is not None and abs(step - cmd.step) < 1e-6)
        if exact and stig_ok and (cmd.step is None or abs(wd - cmd.wd) <= self.tolerance):
            self.clear()
            return Admit.SAMPLE
        if start < self.t_sent:
            return Admit.WAIT                            # scanning when the command was sent
        if abs(wd - cmd.wd) <= self.tolerance and stig_ok:
            self.clear()
            return Admit.SAMPLE
        self.ignored += 1
        age = (start if now is None else now) - self.t_sent
        if self.ignored < self.patience or age < self.patience_s:
            return Admit.WAIT
        if not stig_ok and cmd.stigmator is not None and abs(wd - cmd.wd) <= self.tolerance:
            shown = 'none' if stigmator is None else \
                f'[{stigmator[0] * 1e6:.4f}, {stigmator[1] * 1e6:.4f}] µm'
            self.reason = (f'the instrument did not apply the stigmators '
                           f'[{cmd.stigmator[0] * 1e6:.4f}, {cmd.stigmator[1] * 1e6:.4f}] µm: '
                           f'{self.ignored} frames scanned in the {age:.2f} s after the '
                           f'command show {shown} (tolerance '
                           f'{self.stigmator_tolerance * 1e6:.4f} µm)')
        elif cmd.step is not None:
            self.reason = (f'the instrument puts focus step {cmd.step} at {wd * 1e3:.4f} mm, '
                           f'not at {cmd.wd * 1e3:.4f} mm as the node\'s focus-step scale '
                           f'does ({self.ignored} frames, {age:.2f} s after the command); '
                           'its focus-step map differs: set use_focus_steps false')
        else:
            self.reason = (f'the instrument did not apply the working distance '
                           f'{cmd.wd * 1e3:.4f} mm: {self.ignored} frames scanned in the '
                           f'{age:.2f} s after the command show {wd * 1e3:.4f} mm (tolerance '
                           f'{self.tolerance * 1e6:.2f} µm)')
        return Admit.REFUSED


class RunLimits:
    """The time-out (ROS time from the call) and the frame budget of one job, checked on
    every frame that arrives (``frame``) and between frames (``expired``).

    ROS time 0 is a clock that has not started (``use_sim_time`` before the first
    ``/clock``): the time-out then starts at the first reading of the started clock, not at
    0, else the first ``/clock`` (at the simulation's epoch) would end the job at once. A
    clock that starts again (time going backwards, a new simulation or a bag replayed from
    its start) restarts it the same way."""

    def __init__(self, t_start: float, timeout: float, max_frames: int):
        self.t_start, self.timeout, self.max_frames = t_start, timeout, max_frames
        self.frames = 0                  # every frame that arrived, used or not
        self.last_frame = t_start

    def _rebase(self, t: float) -> None:
        if t > 0.0 and (self.t_start <= 0.0 or t < self.t_start):
            self.t_start = self.last_frame = t

    def frame(self, t: float) -> str | None:
        self._rebase(t)
        self.frames += 1
        self.last_frame = t
        if self.frames > self.max_frames:
            return f'frame budget spent: {self.max_frames} frames in {t - self.t_start:.1f} s'
        return self.expired(t)

    def expired(self, t: float) -> str | None:
        self._rebase(t)
        if t - self.t_start > self.timeout:
            silent = t - self.last_frame
            return (f'timeout after {self.timeout:g} s (frames: {self.frames}'
                    + (f'; none for the last {silent:.1f} s' if silent > 1.0 else '') + ')')
        return None


@dataclass(frozen=True)
class Command:
    wd: float
    step: int | None = None
    stigmator: tuple[float, float] | None = None   # [m]; None: the stigmators stay
    via: tuple[float, ...] = ()      # WDs commanded first, in order, with no frame at them
    #                                  (the instrument applies every command in its order:
    #                                  a WD approached from below by way of a lower one)


class FrameJob:
    """What every job driven frame by frame keeps (``FocusJob``, ``stigmation.
    StigmationJob``): its samples (``history``), how many (``frames``), the last commanded
    working distance (``last``) and its ``phase``, ``done`` once it has ended."""

    history: list[Sample]
    frames: int
    last: float | None
    phase: str

    @property
    def finished(self) -> bool:
        return self.phase == 'done'

    def _first(self, first: Sample) -> None:
        self.history.append(first)
        self.frames = 1
        self.last = first.wd


@dataclass
class FocusJob(FrameJob):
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
    _rose: bool = False             # approached from below: the last commands moved up, the
    #                                 latest run of them by at least approach_margin

    def begin(self, first: Sample) -> Command | None:
        self._first(first)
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
        if self._approach:           # the lower frame of a law's approach from below (a path
            return self._send(self._approach.pop(0))     # beyond max_step): not the law's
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

    def _follow(self, d: Decision) -> Command | None:
        if d.failure is not None:
            return self._fail(d.failure)
        if d.result is not None:
            target = min(max(d.result, self.ctx.wd_min), self.ctx.wd_max)
            self.result = target
            if self.last == target and self._rose:
                # the frame just scanned is at the result, approached from below: the check
                self.status, self.phase = 'converged', 'done'
                return None
            self.phase = 'approach'
            self._approach = []
            return self._send_below(target)
        if d.wd is None:
            return self._fail('the law gave neither a working distance nor a result')
        if d.below:
            return self._send_below(d.wd)
        return self._send(d.wd, d.step)

    def _send_below(self, wd: float) -> Command:
        """``wd`` approached from below: directly when the move is (``from_below``), else by
        way of ``approach_margin`` below it, commanded just before it; as two frames only when
        that path would break ``max_step``."""
        lo, hi = self.ctx.wd_min, self.ctx.wd_max
        target = min(max(wd, lo), hi)
        if self.last is None or from_below(target - self.last, self.approach_margin,
                                           self._rose):
            return self._send(target)
        below = max(target - self.approach_margin, lo)
        if abs(below - self.last) > self.max_step or target - below > self.max_step:
            self._approach.append(target)
            return self._send(below)
        self._rose = from_below(below - self.last, self.approach_margin, self._rose)
        self.last = below
        return dataclasses.replace(self._send(target), via=(below,))

    def _send(self, wd: float, step: int | None = None, clip_step: bool = True) -> Command:
        lo, hi = self.ctx.wd_min, self.ctx.wd_max
        target = min(max(wd, lo), hi)
        if clip_step and self.last is not None and abs(target - self.last) > self.max_step:
            target = self.last + (self.max_step if target > self.last else -self.max_step)
        if target != wd or (step is not None and abs(self.ctx.scale.wd(step) - target) > 0):
            step = None                      # limited: not the step the law asked for
        if self.last is not None:
            rise = target - self.last
            self._rose = from_below(rise, self.approach_margin, self._rose)
        self.last = target
        return Command(target, step)
