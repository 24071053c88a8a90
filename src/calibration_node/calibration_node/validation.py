"""The open-loop validation (ROS-free): the procedure, and the object's drift during the
sinusoidal rotation.

``open_loop_validation`` is the calibration paper's validation as a procedure of ``Step``s that
the node carries out one at a time, each sending back its result: the object focused,
referenced and centred; the revolute joints back to the centre of the ranges; then per model
(the calibrated one first) the servo and the tracking off, the stages' play taken up, the
sinusoids of every revolute joint over the ranges with the stages from that model's inverse
kinematics (led by half the play where they reverse), measured, and tracking on again.

A ``ValidationRun`` collects, from the start of the motion, the object's image position
(tracking, converted to metres with the pixel size) and, in simulation, the true TCP position;
drift is the distance from the first sample (``calibration_node.report.write_validation``
plots the runs like Fig. 6 of the calibration paper).
"""

from __future__ import annotations

import math
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from calibration_node.acquisition import compensate_backlash, sinusoid_trajectory
from calibration_node.procedure import ProcedureFailed, Step
from sem_core.kinematics import KinematicModel

__all__ = ['ValidationFailed', 'ValidationRun', 'ValidationSettings',
           'open_loop_validation']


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


class ValidationFailed(ProcedureFailed):
    """The validation cannot go on; the message says why."""


@dataclass
class ValidationSettings:
    ranges: np.ndarray                  # peak-to-peak of the revolute joints [rad]
    period: float                       # of the sinusoids [s]
    play: np.ndarray                    # the drives' backlash [m, rad per joint]
    max_leg: float                      # legs of the move to the centre, nominal model [rad]
    leg_speed: float                    # … and their speed [rad/s]
    leg_speed_refined: float            # speed of a calibrated model's legs [rad/s]
    use_autofocus: bool = True


def open_loop_validation(models: Sequence[tuple[str, KinematicModel]], q: np.ndarray,
                         centre: np.ndarray, s: ValidationSettings
                         ) -> Generator[Step, Any, list[ValidationRun]]:
    """The steps of the validation of ``models`` (name, model; the first moves the joints
    back to ``centre``, the revolute angles of the acquisition's start) from joints ``q``;
    returns the runs. Raises ValidationFailed when the robot did not follow a run (its
    revolute joints spanned less than half the largest range: a refused trajectory)."""
    runs: list[ValidationRun] = []
    yield Step('prepare', False)
    if np.max(np.abs(np.asarray(q)[3:] - centre)) > 1e-4:
        name, model = models[0]
        good = name == 'calibrated'              # a calibrated model moves in long legs
        yield Step('move_to', (centre, model, math.radians(10.0) if good else s.max_leg,
                               s.leg_speed_refined if good else s.leg_speed),
                   'the move to the centre')
    for k, (name, model) in enumerate(models):
        if k > 0:
            yield Step('ensure_reference')
        yield Step('recentre', what=f'the servo to re-centre before the {name} run')
        yield Step('servo', False)
        if s.use_autofocus:
            yield Step('track', False, 'autofocus tracking off')
        q0 = yield Step('take_up_play', model)
        trajectory = compensate_backlash(sinusoid_trajectory(model, q0, s.ranges, s.period),
                                         s.play)
        run = yield Step('run', (name, trajectory))
        moved = run.revolute_span()
        if moved < 0.5 * float(np.max(s.ranges)):
            raise ValidationFailed(f'the robot did not follow the {name} run (its revolute '
                                   f'joints spanned {math.degrees(moved):.2f}°): refused? see '
                                   'the robot log')
        runs.append(run)
        if s.use_autofocus:
            yield Step('track', True, 'autofocus tracking')
            yield Step('wait_depths', 5)
    return runs
