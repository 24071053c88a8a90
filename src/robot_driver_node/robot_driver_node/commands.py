"""Validation of joint commands and timed trajectories (ROS-free).

A command is accepted as a whole or refused as a whole; a refusal names the index, the joint,
the value and the limit it broke, in one line.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robot_driver_node.backends.base import JointLimits, RobotBackend

__all__ = ['CommandError', 'Trajectory', 'check_positions', 'check_velocities', 'play_step']


# a longer trajectory is refused before it is read: 100 000 points blocked the driver's
# executor (its watchdog and /robot/stop with it) for 1.7 s
MAX_TRAJECTORY_POINTS = 10_000
# ... and one whose bytes could not hold fewer is refused before it is converted: a point of
# six joints with positions, velocities, accelerations and efforts is at most 232 CDR bytes
MAX_TRAJECTORY_BYTES = MAX_TRAJECTORY_POINTS * 232 + 65_536
# a continuous joint (the rotation stage) has no stroke, but a target of 10⁶ rad would turn it
# for days: its targets stay within eight turns either way of zero
CONTINUOUS_BOUND = 8 * 2 * math.pi


class CommandError(ValueError):
    """A refused command; the message is one line for the log."""


def _vector(values: Sequence[float], names: Sequence[str], what: str) -> np.ndarray:
    if len(values) != len(names):
        raise CommandError(f'{what}: {len(values)} values, expected {len(names)} '
                           f'({", ".join(names)})')
    arr = np.asarray(values, dtype=float)
    for i, v in enumerate(arr.tolist()):
        if not math.isfinite(v):
            raise CommandError(f'{what}: index {i} ({names[i]}) value {v!r} is not finite')
    return arr


def check_positions(values, names, lim: JointLimits, what='position command') -> np.ndarray:
    q = _vector(values, names, what)
    lo, hi = lim.lower.tolist(), lim.upper.tolist()
    for i, v in enumerate(q.tolist()):
        if lim.continuous[i]:
            if abs(v) > CONTINUOUS_BOUND:
                raise CommandError(f'{what}: index {i} ({names[i]}) value {v!r} is beyond '
                                   f'±{CONTINUOUS_BOUND:.6g} rad (eight turns; the joint is '
                                   'continuous)')
            continue
        if v < lo[i] or v > hi[i]:
            bound = lo[i] if v < lo[i] else hi[i]
            raise CommandError(f'{what}: index {i} ({names[i]}) value {v!r} is beyond its '
                               f'limit {bound!r} (stroke [{lo[i]!r}, {hi[i]!r}])')
    return q


def check_velocities(values, names, lim: JointLimits, what='velocity command') -> np.ndarray:
    v = _vector(values, names, what)
    vmax = lim.max_velocity.tolist()
    for i, x in enumerate(v.tolist()):
        if abs(x) > vmax[i]:
            raise CommandError(f'{what}: index {i} ({names[i]}) value {x!r} is beyond its '
                               f'limit ±{vmax[i]!r}')
    return v


@dataclass
class Trajectory:
    """Timed joint positions (absolute times, s), sampled by cubic Hermite interpolation
    where velocities are given and linearly where they are not."""

    times: np.ndarray        # (k,)
    positions: np.ndarray    # (k, n)
    velocities: np.ndarray | None

    @staticmethod
    def from_points(start: float, names_in: Sequence[str], names: Sequence[str], points,
                    lim: JointLimits, q_now: np.ndarray, t_now: float) -> Trajectory:
        """``points``: (time_from_start, positions, velocities) tuples in ``names_in`` order.

        The trajectory starts from where the robot is (q_now at t_now) and reaches the
        first point at its time, as a ros2_control trajectory controller does.
        """
        names_in = list(names_in) or list(names)
        if sorted(names_in) != sorted(names):
            raise CommandError(f'trajectory joints {names_in} are not {list(names)}')
        order = [names_in.index(n) for n in names]
        if not points:
            raise CommandError('trajectory has no points')
        times: list[float] = []
        pos: list[np.ndarray] = []
        vel: list[np.ndarray] = []
        has_vel = all(len(p[2]) > 0 for p in points)
        for k, (tfs, p, v) in enumerate(points):
            if not math.isfinite(tfs):
                raise CommandError(f'trajectory point {k}: time {tfs!r} is not finite')
            if times and start + tfs <= times[-1]:
                raise CommandError(f'trajectory point {k}: time_from_start {tfs!r} s is not '
                                   f'after the previous point')
            p_ord = [p[i] for i in order] if len(p) == len(names) else list(p)
            times.append(start + tfs)
            pos.append(check_positions(p_ord, names, lim, f'trajectory point {k}'))
            if has_vel:
                v_ord = [v[i] for i in order] if len(v) == len(names) else list(v)
                vel.append(check_velocities(v_ord, names, lim, f'trajectory point {k}'))
        if times[0] > t_now:
            times = [t_now, *times]
            pos = [np.asarray(q_now, dtype=float), *pos]
            if has_vel:
                vel = [np.zeros(len(names)), *vel]
        return Trajectory(np.array(times), np.array(pos), np.array(vel) if has_vel else None)

    @property
    def end(self) -> float:
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired position and velocity at time t (held at the ends)."""
        ts, P = self.times, self.positions
        if t <= ts[0]:
            return P[0].copy(), np.zeros(P.shape[1])
        if t >= ts[-1]:
            return P[-1].copy(), np.zeros(P.shape[1])
        k = int(np.searchsorted(ts, t)) - 1
        h = ts[k + 1] - ts[k]
        s = (t - ts[k]) / h
        if self.velocities is None:
            return P[k] + s * (P[k + 1] - P[k]), (P[k + 1] - P[k]) / h
        V = self.velocities
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, \
            s**3 - s**2
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, \
            3 * s**2 - 2 * s
        q = h00 * P[k] + h10 * h * V[k] + h01 * P[k + 1] + h11 * h * V[k + 1]
        qd = (d00 * P[k] + d10 * h * V[k] + d01 * P[k + 1] + d11 * h * V[k + 1]) / h
        return q, qd


def play_step(backend: RobotBackend, traj: Trajectory, t: float) -> bool:
    """One control step of a trajectory at time t, as a ros2_control trajectory controller
    plays it: the sampled set-point and its velocity tracked before its end; from its end on,
    a move to its last point (the controller's own profile) and True: the trajectory is done."""
    if t >= traj.end:
        backend.move_absolute(traj.positions[-1])
        return True
    backend.track(*traj.sample(t))
    return False
