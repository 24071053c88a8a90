"""Point-link acquisition and open-loop validation (ROS-free): what to command and when.

Acquisition (``PointLinkAcquisition``). For every configuration of the design the three
revolute joints are moved to their new angles in legs of at most ``max_leg``, each leg a timed
trajectory whose stages come from the (nominal) model's inverse kinematics so that the model's
TCP stays where it is; the visual servo is off during a leg (the robot obeys the last command
kind) and on between legs, re-centring the object before the next leg starts (within
``recentre_px``). After the last leg the servo and the autofocus tracking hold the object on the
fixed 3-D point (image centre, reference depth); once the image error is within
``converge_px`` and the depth error within ``depth_tolerance`` on ``converge_frames``
consecutive servo frames, the joints are averaged over the next ``average_frames`` frames (a
frame out of tolerance restarts the count) and recorded; with ``hold_depth`` the servo's
depth axis is held over the averaged frames (the image axes still servo), so that the depth
measured from focus over that window is that of an object standing still. The legs' model is
refined as configurations come in (the tool first, then the full point-link solution), so that
later legs can be longer, and faster as far as the object's drift in the image over the last
legs allows (``leg_speed``). A configuration that does not get there within ``timeout`` (ROS
seconds, from its first leg) is skipped and counted, never recorded. The recorded joints are
corrected by the mean residual centring error measured over the averaged frames
(``centred``).

Design (``design_orientations``): a Lissajous path through the paper's ranges (default) or
a Latin hypercube in nearest-neighbour order; the nominal model's error grows with the
rotation (tens of µm per degree), so consecutive configurations must be close.

Validation (``sinusoid_trajectory``). The paper's open-loop test: each revolute joint follows
θ_i(t) = (Δθ_i / 2) sin(2π k_i φ(t) / T) with Δθ = (6°, 7.5°, 75°), k = (2, 3, 1) and a phase
φ that starts and ends at rest, the stages
computed by the model's inverse kinematics so that its TCP stays on its start point; the
drift of the object is measured (image, and truth in simulation) for each model.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Generator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from calibration_node.point_link import PointLinkSolver
from calibration_node.procedure import ProcedureFailed, Step
from sem_core.kinematics import KinematicModel

MAX_TOOL_CHANGE = 5e-3      # m: a refined tool farther than this from nominal is not trusted

__all__ = ['AcquisitionSettings', 'Convergence', 'PointLinkAcquisition', 'design_orientations',
           'despiked_last', 'leg_trajectory', 'sinusoid_trajectory', 'take_up_play']


def design_orientations(n: int, ranges, seed: int = 0, start=(0.0, 0.0, 0.0),
                        kind: str = 'lissajous') -> np.ndarray:
    """(n, 3) revolute angles about ``start`` within ±ranges/2.

    ``lissajous`` (default): a closed-form path through the whole box, the rotation stage (the
    widest range) sweeping 0 → +Δ/2 → −Δ/2 while the goniometer axes run 3.5 and 2.5 sine
    periods, all starting at the start pose: every joint covers its full range several times
    (each axis' direction and offset is observed) and consecutive configurations are a few
    degrees apart (the shortest path that still fills the box, so the object stays in view
    between re-centrings with nothing better than the nominal model). ``random``: a Latin
    hypercube (each joint's range in n strata, each hit once) in nearest-neighbour order from
    the start.
    """
    ranges = np.asarray(ranges, dtype=float)
    start = np.asarray(start, dtype=float)
    if kind == 'lissajous':
        s = np.arange(1, n + 1) / n
        u = np.stack([np.sin(2 * math.pi * 3.5 * s), np.sin(2 * math.pi * 2.5 * s),
                      np.sin(1.5 * math.pi * s)], axis=1)
        return start + 0.5 * ranges * u
    if kind != 'random':
        raise ValueError(f'unknown design {kind!r} (lissajous, random)')
    rng = np.random.default_rng(seed)
    u = np.stack([(rng.permutation(n) + rng.uniform(0.0, 1.0, n)) / n
                  for _ in range(len(ranges))], axis=1)
    pts = start + (u - 0.5) * ranges
    scale = np.where(ranges > 0, ranges, 1.0)
    left = list(range(n))
    here = start
    order = []
    while left:
        d = np.linalg.norm((pts[left] - here) / scale, axis=1)
        k = left.pop(int(np.argmin(d)))
        order.append(k)
        here = pts[k]
    return pts[order]


def leg_trajectory(model: KinematicModel, q_now, theta_end, speed: float,
                   points: int = 5) -> list[tuple[float, np.ndarray]]:
    """Timed joint positions (time from start [s], q) from q_now to the revolute angles
    theta_end, the model's TCP held where it is at q_now; the largest revolute motion runs at
    ``speed`` [rad/s]."""
    q_now = np.asarray(q_now, dtype=float)
    p = model.tcp_position(q_now)
    th0, th1 = q_now[3:], np.asarray(theta_end, dtype=float)
    duration = max(float(np.max(np.abs(th1 - th0))) / speed, 0.05)
    out = []
    for k in range(1, points + 1):
        s = k / points
        q = q_now.copy()
        q[3:] = th0 + (th1 - th0) * s
        out.append((duration * s, model.inverse_position(p, q)))
    return out


def sinusoid_trajectory(model: KinematicModel, q_start, ranges, period: float,
                        harmonics=(2, 3, 1), dt: float = 0.05) -> list[tuple[float, np.ndarray]]:
    """The open-loop validation motion: one period of the three sinusoids, stages from the
    model's inverse kinematics holding its TCP on its position at q_start. The phase runs
    through the warp φ(t) = t − (T/2π) sin(2πt/T), so that the motion starts and ends at rest
    (a step of velocity at the start would be an acceleration transient, not a model error).

    Points ``dt`` apart: the robot interpolates linearly between them, which cuts each
    reversal of a stage by a·dt²/8 and, behind a play, crosses it within one interval. At
    0.25 s that alone drove the true TCP 1.41 µm off at a reversal of j3 (T = 120 s, an
    experiment's model, ROS-free replica with the stages' play), against 0.54 µm at 0.05 s —
    the model's own error along the path."""
    q_start = np.asarray(q_start, dtype=float)
    p = model.tcp_position(q_start)
    amp = np.asarray(ranges, dtype=float) / 2
    k = np.asarray(harmonics, dtype=float)
    n = max(int(math.ceil(period / dt)), 2)
    out = []
    for i in range(1, n + 1):
        t = period * i / n
        phase = t - period / (2 * math.pi) * math.sin(2 * math.pi * t / period)
        q = q_start.copy()
        q[3:] = q_start[3:] + amp * np.sin(2 * math.pi * k * phase / period)
        out.append((t, model.inverse_position(p, q)))
    return out


def compensate_backlash(points: list[tuple[float, np.ndarray]], backlash,
                        v_still: float = 2e-7) -> list[tuple[float, np.ndarray]]:
    """Drive set-points that put the stages (behind a play of ``backlash`` per axis) on the
    given targets: the drive leads each target by half the play in the direction the target
    moves. Where a target moves slower than ``v_still`` the lead of its last motion is held
    (before its first motion, that of the first), so the play is crossed once per reversal,
    between the two points where the motion changes direction. A lead that decayed with the
    speed (b/2 · tanh(v / v_still), the previous rule) let the drive back off while the target
    still crept on as the motion came to rest, and the stage stopped short: 0.3 µm per stage
    at the end of the validation motion. Velocity by central differences of the points."""
    half = np.asarray(backlash, dtype=float) / 2
    if not np.any(half > 0) or len(points) < 2:
        return points
    t = np.array([p[0] for p in points])
    drive = np.array([p[1] for p in points]) + half * _leads(points, v_still)
    return [(float(ti), qi) for ti, qi in zip(t, drive, strict=True)]


def _leads(points: list[tuple[float, np.ndarray]], v_still: float) -> np.ndarray:
    """(n, axes): per point, the sign of the axis' motion there (held through pauses, before
    its first motion that of the first; 0 for an axis that never moves)."""
    t = np.array([p[0] for p in points])
    q = np.array([p[1] for p in points])
    v = np.gradient(q, t, axis=0)
    lead = np.zeros_like(q)
    for j in range(q.shape[1]):
        moving = np.abs(v[:, j]) >= v_still
        if not moving.any():
            continue
        current = np.sign(v[np.argmax(moving), j])
        for k in range(len(t)):
            if moving[k]:
                current = np.sign(v[k, j])
            lead[k, j] = current
    return lead


def take_up_play(drive, points: list[tuple[float, np.ndarray]], backlash,
                 v_still: float = 2e-7) -> tuple[np.ndarray, np.ndarray]:
    """Before a motion along ``points`` (stage targets) that starts from wherever the stages
    sit in their play: the drive position that pushes each stage along its first motion (the
    drive a full play that way, which moves the stage by up to the play), and the stages'
    position once it is reached, then known exactly: half the play behind the drive. The
    motion's first drive set-point (its target plus half the play, ``compensate_backlash``)
    is then where the drive already is, so the motion does not start by crossing the play.

    Started instead from an estimate of the stages (the dead band followed through sampled
    joint_states), an error e of it leaves the true stages off their targets by e — a jump at
    the start or a lag until the targets pass them — up to half the play. Taken up the other
    way (the drive a full play against the motion), the motion's first 0.05 s crossed the
    play at 40 µm/s and the drive's lag overshot it: 0.46 µm of TCP error that took 2 s to
    go (ROS-free replica of the robot's tracking)."""
    b = np.asarray(backlash, dtype=float)
    lead = _leads(points, v_still)[0] if len(points) >= 2 else np.zeros_like(b)
    lead = np.where(b > 0, lead, 0.0)
    take = np.asarray(drive, dtype=float) + lead * b
    return take, take - lead * b / 2


@dataclass
class AcquisitionSettings:
    n_configurations: int = 50
    ranges: tuple[float, float, float] = tuple(np.radians([6.0, 7.5, 75.0]).tolist())
    seed: int = 0
    max_leg: float = math.radians(0.5)      # largest revolute motion of one leg [rad] …
    max_leg_refined: float = math.radians(3.0)   # … once the running model is refined
    refine_after: int = 3                   # recorded configurations before refining
    speed: float = math.radians(1.0)        # revolute speed along a leg [rad/s] …
    speed_refined: float = math.radians(1.0)    # … at most, once the model is refined …
    leg_drift: float = 2e-6                 # … as the drift measured allows [m/s in image]
    recentre_px: float = 3.0                # between legs: re-centred within [px]
    converge_px: float = 0.5                # recorded when within [px] …
    depth_tolerance: float = 3e-6           # … and within this of the reference depth [m] …
    converge_frames: int = 5                # … for this many frames
    average_frames: int = 10                # joints averaged over this many frames
    timeout: float = 60.0                   # per configuration [s]
    hold_depth: bool = False                # the servo's depth axis held while averaging
    arrive_tol: float = 1e-5                # a leg has arrived when within [rad]


class Convergence:
    """The convergence rule on servoed frames: the image error within ``converge_px`` on each
    of ``converge_frames`` consecutive frames and their mean depth error within
    ``depth_tolerance`` (depth from focus is noisy frame to frame; NaN: depth not driven);
    then the joints and the camera-frame errors of the next ``average_frames`` such frames
    are collected. A frame beyond ``converge_px`` restarts the count."""

    def __init__(self, s: AcquisitionSettings):
        self.s = s
        self.reset()

    def reset(self) -> None:
        """A new configuration: nothing counted, no depth measured."""
        self.measured: list[float] = []          # the better depth errors given, in order
        self.restart()

    def restart(self) -> None:
        """A frame out of tolerance: the count starts again (the depths measured so far
        are kept: they are the series a spike is judged against)."""
        self.window: list[float] = []          # depth errors of the good frames so far
        self.samples: list[np.ndarray] = []
        self.errors: list[np.ndarray] = []

    @property
    def converged(self) -> bool:
        w = self.window[-self.s.converge_frames:]
        if len(w) < self.s.converge_frames:
            return False
        d = [v for v in w if not math.isnan(v)]
        return not d or abs(float(np.mean(d))) <= self.s.depth_tolerance

    @property
    def averaged(self) -> bool:
        return len(self.samples) >= self.s.average_frames

    def frame(self, error_px: float, error_cam: np.ndarray, q: np.ndarray,
              depth: float | None = None) -> None:
        """``error_cam``: the servo's error in the camera frame [m] (x, y image, z depth;
        z NaN when the depth is not measured); the convergence rule judges it. ``depth``: a
        better measurement of the depth error (autofocus/depth_fit), recorded instead of z."""
        if not error_px <= self.s.converge_px:
            self.restart()
        elif not self.converged:
            self.window.append(float(error_cam[2]))
        else:
            self.samples.append(np.asarray(q, dtype=float))
            self.errors.append(np.array(error_cam, dtype=float))
        if depth is not None and math.isfinite(depth) and (
                not self.measured or depth != self.measured[-1]):   # a new fit (one per
            self.measured.append(float(depth))                      # depth, not per frame)

    def residual(self) -> np.ndarray:
        """Mean camera-frame error over the collected frames [m]; its depth, when better
        measurements were given, is the last one (a fit over the recent samples: the window
        of the averaged joints when both span the same time) unless it is a spike
        (``despiked_last``)."""
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RuntimeWarning)      # an all-NaN depth column
            e = np.nanmean(np.array(self.errors), axis=0) if self.errors else np.zeros(3)
        if self.measured:
            e[2] = despiked_last(self.measured)
        return np.where(np.isfinite(e), e, 0.0)


def centred(q, e, model: KinematicModel, R_base_cam: np.ndarray) -> np.ndarray:
    """Joints q at which the TCP was off the fixed point by ``e`` in the camera frame [m]
    (⁰R_c e in the base), moved through the model's stage axes to where it would have been
    at the point: q_p − A⁻¹ ⁰R_c e. The axes' error enters as a fraction of e (e is µm)."""
    q = np.array(q, dtype=float)
    _, A = model.prismatic_map(q)
    q[:3] -= np.linalg.solve(A, np.asarray(R_base_cam, dtype=float) @ np.asarray(e, float))
    return q


def despiked_last(values, k: float = 3.0) -> float:
    """The last of a series of measurements, or the median of the last three when the last
    is a spike: farther from that median than ``k`` robust standard deviations of the
    series' steps (1.4826 × the median absolute step). The parabola fit of autofocus
    tracking jumps now and then (by 60-170 µm on a series that otherwise moves by about 1
    µm per fit); recording such a jump as the depth residual put a configuration 71 µm off
    the fixed point along the beam and, through the tool fitted to it, threw the object out
    of the field on the next leg (a graph test run). With fewer than three values the last
    one is returned."""
    v = np.asarray(values, dtype=float)
    if len(v) < 3:
        return float(v[-1])
    med = float(np.median(v[-3:]))
    steps = np.abs(np.diff(v))
    sigma = 1.4826 * float(np.median(steps))
    return med if abs(v[-1] - med) > k * sigma else float(v[-1])


@dataclass
class PointLinkAcquisition:
    model: KinematicModel
    settings: AcquisitionSettings
    start: np.ndarray                       # joints at the start
    R_base_cam: np.ndarray = field(default_factory=lambda: np.eye(3))
    design: np.ndarray | None = None        # (n, 3) revolute angles; None: the settings' design
    recorded: list[np.ndarray] = field(default_factory=list)   # the data set's joints
    # per record: its averaged joints and its residual centring error (camera frame) [m]
    averaged: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    index: int = 0
    phase: str = 'move'                     # move, travel, recentre, converge, done
    error_px: float = math.nan
    error_depth: float = math.nan
    reason: str = ''

    def __post_init__(self):
        s = self.settings
        if self.design is None:
            self.design = design_orientations(s.n_configurations, s.ranges, s.seed,
                                              np.asarray(self.start, dtype=float)[3:])
        self.design = np.atleast_2d(np.asarray(self.design, dtype=float))
        self._t_config: float | None = None
        self._leg_end: np.ndarray | None = None
        self._t_leg_end = 0.0
        self.convergence = Convergence(s)
        self.convergence_residual = np.zeros(3)
        self.nominal = self.model
        self.refined = ''                   # how the running model was refined, if it was
        self.drift_rates: list[float] = []  # image drift per radian of the last legs [m/rad]
        self._leg_angle = 0.0
        self._leg_start_xy: np.ndarray | None = None     # servo error before the leg [m]
        self._last_xy: np.ndarray | None = None
        self._after_leg = False
        self.depth_axis = True              # the servo's depth axis as last asked

    @property
    def total(self) -> int:
        assert self.design is not None          # __post_init__ sets it
        return len(self.design)

    @property
    def target(self) -> np.ndarray:
        assert self.design is not None
        return self.design[min(self.index, self.total - 1)]

    def cancel(self, reason: str = 'cancelled') -> None:
        self.phase, self.reason = 'done', reason

    # -- events --------------------------------------------------------------------------

    def servo_frame(self, error_px: float, error_cam: np.ndarray, q: np.ndarray,
                    depth: float | None = None) -> None:
        """One servoed frame: its image error [px], camera-frame error [m] (z: depth, NaN
        when not measured), the joints at the time and, if any, the better measured depth
        error to record (``Convergence.frame``)."""
        self.error_px, self.error_depth = error_px, float(error_cam[2])
        xy = np.asarray(error_cam[:2], dtype=float)
        if self._after_leg and self._leg_start_xy is not None and np.all(np.isfinite(xy)):
            self._after_leg = False
            if self._leg_angle >= self.settings.max_leg / 2:     # short legs: noise / angle
                rate = float(np.linalg.norm(xy - self._leg_start_xy)) / self._leg_angle
                self.drift_rates = [*self.drift_rates[-1:], rate]
        self._last_xy = xy
        if self.phase == 'converge':
            self.convergence.frame(error_px, error_cam, q, depth)

    def step(self, t: float, q: np.ndarray) -> Step | None:
        """Advance at ROS time t with the measured joints q; the step to take, if any:
        ``trajectory`` (a leg), ``servo`` (on, to re-centre), ``depth_axis``, ``recorded``
        (the averaged joints) or ``skipped`` (the reason)."""
        s = self.settings
        if self.phase == 'done':
            return None
        if self._t_config is None:
            self._t_config = t
        if t - self._t_config > s.timeout and self.phase != 'move':
            self.skipped.append(self.index)
            reason = (f'configuration {self.index + 1} did not converge within {s.timeout:.0f} '
                      f's (last error {self.error_px:.2f} px, depth '
                      f'{self.error_depth * 1e6:+.2f} µm): skipped')
            self._next()
            return Step('skipped', reason)
        drive = not (s.hold_depth and self.phase == 'converge' and self.convergence.converged)
        if drive != self.depth_axis:
            self.depth_axis = drive
            return Step('depth_axis', drive)
        q = np.asarray(q, dtype=float)
        if self.phase == 'move':
            th = self.target
            d = th - q[3:]
            big = float(np.max(np.abs(d)))
            leg = s.max_leg_refined if self.refined else s.max_leg
            end = th if big <= leg else q[3:] + d * (leg / big)
            traj = leg_trajectory(self.model, q, end, self.leg_speed())
            self._leg_end, self._t_leg_end = end, t + traj[-1][0]
            self._leg_angle = float(np.max(np.abs(end - q[3:])))
            self._leg_start_xy, self._after_leg = self._last_xy, False
            self.phase = 'travel'
            return Step('trajectory', traj)
        if self.phase == 'travel':
            arrived = np.max(np.abs(q[3:] - self._leg_end)) <= s.arrive_tol
            if arrived or t > self._t_leg_end + 2.0:
                self.phase = 'recentre'
                self.error_px = math.nan
                self._after_leg = True        # the next servo frame measures the drift
                return Step('servo', True)
            return None
        if self.phase == 'recentre':
            last = np.max(np.abs(self.target - q[3:])) <= s.arrive_tol
            if last:
                self.phase = 'converge'
                self.convergence.reset()
                return None
            if self.error_px <= s.recentre_px:
                self.phase = 'move'           # the node turns the servo off for each leg
            return None
        if self.phase == 'converge' and self.convergence.averaged:
            q_mean = np.mean(self.convergence.samples, axis=0)
            self.convergence_residual = self.convergence.residual()
            self.averaged.append((q_mean, self.convergence_residual))
            self.recorded.append(centred(q_mean, self.convergence_residual, self.stage_axes,
                                         self.R_base_cam))
            self._refine()
            self.recentre_records()
            self._next()
            return Step('recorded', self.recorded[-1])
        return None

    def procedure(self, what: str = 'the acquisition', moves_only: bool = False
                  ) -> Generator[Step, Any, str]:
        """The acquisition as a procedure (``calibration_node.procedure``): polled every tick,
        the servo paused before each leg and resumed by the acquisition's ``servo`` steps;
        returns why it ended. ``moves_only`` (the validation's moves): nothing is recorded
        and a configuration skipped fails the procedure."""
        servo_on = True
        while self.phase != 'done':
            t, q = yield Step('poll')
            step = self.step(t, q)
            if step is None:
                continue
            if step.kind == 'trajectory' and servo_on:
                yield Step('servo', False)
            if step.kind in ('trajectory', 'servo'):
                servo_on = step.kind == 'servo'
            if moves_only and step.kind == 'skipped':
                raise ProcedureFailed(f'{what}: {step.value}')
            if moves_only and step.kind == 'recorded':
                continue
            yield step
        return self.reason

    def recentre_records(self) -> None:
        """Every record centred again through the current ``stage_axes`` (from its averaged
        joints and residual, ``centred``) once they are a point-link solution's: the records
        made before the first one went through the nominal axes. Each solution is fitted to
        the records centred through the previous one's axes, whose error on a record is a
        fraction of its residual: the records converge with the solution."""
        if self.stage_axes is not self.nominal:
            self.recorded = [centred(q, e, self.stage_axes, self.R_base_cam)
                             for q, e in self.averaged]

    @property
    def stage_axes(self) -> KinematicModel:
        """The model whose stage axes remove a record's residual centring error: the running
        point-link solution once there is one (it calibrates them), else the nominal model.
        The nominal axes are 2.2 % off the simulated robot's (j3 tilted by 21 mrad), and
        along the beam the residual is micrometres (up to ~20 µm with ``hold_depth``): 0.02 µm
        of image-plane error per µm of depth (a slope of 0.018-0.025 in the records of four
        experiment runs), 0.0002 through a point-link solution's axes; the earlier records
        are centred again through them (``recentre_records``)."""
        return self.model if self.refined.startswith('point-link') else self.nominal

    def leg_speed(self) -> float:
        """The revolute speed of the next leg [rad/s]: ``speed`` with the nominal model;
        once the model is refined, the speed at which the object would drift in the image by
        ``leg_drift`` per second at the largest drift per radian measured over the last two
        legs (image error after the leg minus before it, legs of at least half ``max_leg``),
        within [``speed``, ``speed_refined``]. The refined model's drift is measured, not
        assumed: with a tool fitted to 4 configurations a 3° leg at a fixed 1°/s threw the
        object out of the field (a test run), while later models drift a few px per degree."""
        s = self.settings
        if not self.refined or not self.drift_rates or s.leg_drift <= 0:
            return s.speed
        rate = max(self.drift_rates)
        fast = s.leg_drift / rate if rate > 0 else math.inf
        return float(min(max(fast, s.speed), max(s.speed_refined, s.speed)))

    def _refine(self) -> None:
        """The running model of the legs: the nominal one with its tool fitted once
        ``refine_after`` configurations are recorded, the full point-link solution once
        there are enough for it. The nominal model's error is dominated by where the object
        sits on the tool (mm); fitting it lets the legs grow from ``max_leg`` to
        ``max_leg_refined``. The recorded joints depend on it only through its stage axes
        (``stage_axes``)."""
        n = len(self.recorded)
        if n < max(self.settings.refine_after, 3):     # 3: the tool and p over-determined
            return
        solver = PointLinkSolver(self.nominal)
        q = np.array(self.recorded)
        try:
            if n >= 20:
                model, how = solver.solve(q, folds=0).model, f'point-link solution of {n}'
            else:
                model, how = solver.fit_subset(q), f'tool fitted to {n}'
        except (ValueError, np.linalg.LinAlgError) as exc:
            self.reason = f'refinement failed ({exc}); legs keep the previous model'
            return
        change = np.linalg.norm(model.tool - self.nominal.tool)
        if change > MAX_TOOL_CHANGE:                      # an ill-conditioned early fit
            self.reason = (f'refinement rejected: the tool moved {change * 1e3:.1f} mm from '
                           'nominal; legs keep the previous model')
            return
        self.model, self.refined = model, how + ' configurations'

    def _next(self) -> None:
        self.index += 1
        self._t_config = None
        self.convergence.reset()
        if self.index >= self.total:
            self.phase = 'done'
            self.reason = (f'{len(self.recorded)} of {self.total} configurations recorded, '
                           f'{len(self.skipped)} skipped')
        else:
            self.phase = 'move'
