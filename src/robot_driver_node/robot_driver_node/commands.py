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


def _rows(rows, n: int, names: Sequence[str], what: str) -> np.ndarray:
    """k rows of n values as a (k, n) array; a row of another length is refused, naming it."""
    if isinstance(rows, np.ndarray) and rows.ndim == 2 and rows.shape[1] == n:
        return rows.astype(float, copy=False)
    for k, row in enumerate(rows):
        if len(row) != n:
            raise CommandError(f'{what} {k}: {len(row)} values, expected {n} '
                               f'({", ".join(names)})')
    return np.array([list(r) for r in rows], dtype=float).reshape(len(rows), n)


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
        """``points``: (time_from_start, positions, velocities) tuples in ``names_in`` order;
        see ``from_arrays``."""
        if not points:
            raise CommandError('trajectory has no points')
        return Trajectory.from_arrays(start, names_in, names, [p[0] for p in points],
                                      [p[1] for p in points], [p[2] for p in points], lim,
                                      q_now, t_now)

    @staticmethod
    def from_arrays(start: float, names_in: Sequence[str], names: Sequence[str], times,
                    positions, velocities, lim: JointLimits, q_now: np.ndarray,
                    t_now: float) -> Trajectory:
        """k times from start [s], k rows of positions and k of velocities (a (k, n) array
        or rows; velocities are used only if every point has them), in ``names_in`` order.

        Checked as a whole, in arrays; the refusal names the first point that breaks a rule.
        The trajectory starts from where the robot is (q_now at t_now) and reaches the
        first point at its time, as a ros2_control trajectory controller does.
        """
        names_in = list(names_in) or list(names)
        if sorted(names_in) != sorted(names):
            raise CommandError(f'trajectory joints {names_in} are not {list(names)}')
        order = [names_in.index(n) for n in names]
        tfs = np.asarray(times, dtype=float)
        k = len(tfs)
        if k == 0:
            raise CommandError('trajectory has no points')
        n = len(names)
        pos = _rows(positions, n, names, 'trajectory point')[:, order]
        has_vel = velocities.shape[1] > 0 if isinstance(velocities, np.ndarray) and \
            velocities.ndim == 2 else all(len(v) > 0 for v in velocities)
        vel = _rows(velocities, n, names, 'trajectory point')[:, order] if has_vel else None
        t = start + tfs

        def first(mask: np.ndarray) -> int:
            hits = np.flatnonzero(mask)
            return int(hits[0]) if hits.size else k

        with np.errstate(invalid='ignore'):
            bad_time = first(~np.isfinite(tfs))
            bad_order = first(np.concatenate([[False], np.diff(t) <= 0]))
            lo = np.where(lim.continuous, -CONTINUOUS_BOUND, lim.lower)
            hi = np.where(lim.continuous, CONTINUOUS_BOUND, lim.upper)
            bad_pos = first(np.any(~np.isfinite(pos) | (pos < lo) | (pos > hi), axis=1))
            bad_vel = k if vel is None else first(np.any(~np.isfinite(vel) |
                                                       (np.abs(vel) > lim.max_velocity), axis=1))
        j = min(bad_time, bad_order, bad_pos, bad_vel)
        if j < k:                   # the scalar checks of that point say what is wrong
            if j == bad_time:
                raise CommandError(f'trajectory point {j}: time {tfs[j]!r} is not finite')
            if j == bad_order:
                raise CommandError(f'trajectory point {j}: time_from_start {tfs[j]!r} s is '
                                   'not after the previous point')
            check_positions(pos[j].tolist(), names, lim, f'trajectory point {j}')
            if vel is not None:
                check_velocities(vel[j].tolist(), names, lim, f'trajectory point {j}')
        if t[0] > t_now:
            t = np.concatenate([[t_now], t])
            pos = np.vstack([np.asarray(q_now, dtype=float), pos])
            if vel is not None:
                vel = np.vstack([np.zeros(n), vel])
        return Trajectory(t, pos, vel)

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
