"""Visual-servoing control laws (ROS-free).

- ``centering_velocity`` — the calibration paper's loop: e = q_t − c in the camera frame
  (image error × pixel size, and the depth error from focus), TCP velocity −λ ⁰R_c e,
  turned into prismatic-joint velocities with the kinematic model.
- ``optimal_control`` and ``RlsJacobian`` — the IBVS comparison paper: the optimal controller
  u = −(T Jᵀ Q T J + L)⁻¹ T Jᵀ Q (f − f*) and the recursive-least-squares composite Jacobian
  (eqs. 11–13, forgetting factor λ, moving-target term).
- ``PlayCrossing`` — ours: a velocity servo on stages with play takes the play up at once
  when its wanted motion reverses, instead of crawling through it.
- ``pbvs_velocity`` — the stereo paper: q̇ = −λ (c1 M_w)⁻¹ e (its camera-to-world
  transforms, ``StereoCalibration``, are in ``camera_calibration``).
"""

from __future__ import annotations

import numpy as np

from sem_core.transmission import follow_play

__all__ = ['PlayCrossing', 'RlsJacobian', 'centering_velocity', 'clamp', 'optimal_control',
           'pbvs_velocity']


def clamp(v: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Scale the whole vector down so that every component is within its limit (keeps the
    direction, unlike clipping each axis)."""
    v = np.asarray(v, dtype=float)
    worst = np.max(np.abs(v) / np.where(limits > 0, limits, np.inf))
    return v / worst if worst > 1.0 else v


def centering_velocity(error_cam: np.ndarray, gain: float, R_base_cam: np.ndarray,
                       prismatic_axes: np.ndarray) -> np.ndarray:
    """Prismatic joint velocities q̇ = −λ A⁻¹ ⁰R_c e for a camera-frame error e [m].

    ``prismatic_axes`` is A, the TCP velocity in the base frame per unit prismatic joint
    velocity (the model's translational Jacobian columns of the stages).
    """
    v_base = -gain * (R_base_cam @ np.asarray(error_cam, dtype=float))
    return np.linalg.solve(prismatic_axes, v_base)


def optimal_control(J: np.ndarray, error: np.ndarray, T: float, Q: np.ndarray,
                    L: np.ndarray) -> np.ndarray:
    """u = −(T Jᵀ Q T J + L)⁻¹ T Jᵀ Q (f(k) − f*(k+1)) (eq. 16); ``error`` is f(k) − f*(k+1)."""
    TJ = T * np.asarray(J, dtype=float)
    return -np.linalg.solve(TJ.T @ Q @ TJ + L, TJ.T @ Q @ np.asarray(error, dtype=float))


class PlayCrossing:
    """Velocity commands that cross each stage's play when the wanted motion reverses.

    A stage follows its drive (the encoder ``joint_states`` reports) through a dead band of
    ``play`` (``sem_core.transmission.follow_play``). A proportional servo holding a target
    reverses often (slow image drift, a new target behind it); its velocity then first moves
    the drive across the whole play at the speed of a small error — 2 µm at 14 nm/s for a
    0.1-px error at ×8300 — and the stage does not move meanwhile: held 20 s, the sphere
    drifted 0.29 px with the servo seeing the error all along. Here the stage position is
    estimated from the encoders through the play; once the wanted direction on an axis has
    held for ``persist`` commands (8: a sign that noise keeps that long once in 2⁷; with 3,
    noise on a converged servo at 0.5 s frames crossed every few seconds and each crossing
    bumped the stage by the prediction's error, 0.1–0.7 µm: 0 of 50 configurations of the
    main job converged), the drive is sent
    to the side of the play that pushes the stage that way (95 % of the way within
    ``crossing`` s: the gap times 3/``crossing``), on top of the servo's velocity. The
    drive's position now is its last reading plus the velocities sent since (``sent``):
    joint_states arrive late on a loaded machine (0.2 s of simulated time at a real-time
    factor of 8), and a crossing computed from the reading alone carried the drive 0.75 µm
    past the play, pushing the stage. ``command`` is called each time the
    velocity is sent, so the crossing term shrinks as the drive closes the gap.
    """

    def __init__(self, play, crossing: float = 1.5, persist: int = 8):
        self.half = np.asarray(play, dtype=float) / 2
        self.crossing, self.persist = crossing, persist
        self.drive: np.ndarray | None = None
        self.t_drive = -np.inf
        self.stage: np.ndarray | None = None
        self.direction = np.zeros(len(self.half))
        self.count = np.zeros(len(self.half), dtype=int)
        self.history: list[tuple[float, np.ndarray]] = []    # velocities sent (t, v)

    @property
    def active(self) -> bool:
        return self.crossing > 0 and bool(np.any(self.half > 0))

    def joints(self, drive: np.ndarray, t: float) -> None:
        """Every joint_states (stamp ``t``), in order (the dead band depends on the path)."""
        drive = np.asarray(drive, dtype=float)
        self.stage = drive.copy() if self.stage is None else \
            follow_play(self.stage, drive, 2 * self.half)
        self.drive, self.t_drive = drive, t
        keep = [i for i, (ts, _) in enumerate(self.history) if ts > t]
        first = keep[0] - 1 if keep else len(self.history) - 1     # the one running at t
        self.history = self.history[max(first, 0):]

    def sent(self, t: float, v: np.ndarray) -> None:
        """A velocity sent to the drives at ``t`` (ROS time), whatever its origin."""
        if self.active:
            self.history.append((t, np.asarray(v, dtype=float)))

    def predicted(self, now: float) -> np.ndarray | None:
        """The drives' position at ``now``: the last reading plus what was sent since."""
        if self.drive is None:
            return None
        p = self.drive.copy()
        for i, (ts, v) in enumerate(self.history):
            end = self.history[i + 1][0] if i + 1 < len(self.history) else now
            start = max(ts, self.t_drive)
            if end > start:
                p += v * (min(end, now) - start)
        return p

    def wanted(self, v: np.ndarray) -> None:
        """A new servo command (one per frame): counts how long each direction has held.
        ``v``: the part of the command that should cross the play — not one driven by a
        noisy measurement (depth from focus, ±10 µm frame to frame in the calibration), whose
        alternating small corrections the play had kept off the stages: crossed, they moved
        the stages, the nominal model turned them into image motion, and 6 of 18
        configurations of the calibration test never settled within 1 px."""
        d = np.sign(np.asarray(v, dtype=float))
        same = d == self.direction
        self.count = np.where(same, self.count + 1, 1)
        self.direction = d

    def command(self, v: np.ndarray, now: float) -> np.ndarray:
        """``v`` plus the drive velocity that takes up the play where it is due."""
        v = np.asarray(v, dtype=float)
        drive = self.predicted(now) if self.active else None
        if drive is None or self.stage is None:
            return v
        stage = follow_play(self.stage, drive, 2 * self.half)
        engage = stage + self.direction * self.half     # the drive pushing that way
        gap = engage - drive
        # only where the velocity sent goes that way too: on an axis that a (noisy) depth
        # correction drives against the image's direction, a crossing toward the image's
        # side kept the depth from being corrected at all (+261 µm in the main job)
        due = (self.half > 0) & (self.direction != 0) & (self.count >= self.persist) \
            & (gap * self.direction > 0) & (np.sign(v) == self.direction)
        # gap / τ with τ = crossing / 3: 95 % of the play in ``crossing`` s; one send period
        # (≤ crossing / 3, the node keeps to that) never carries the drive past the gap
        return np.where(due, v + gap * (3.0 / self.crossing), v)


class RlsJacobian:
    """Composite Jacobian Ĵ (features per joint) by recursive least squares (eqs. 11–13).

    With ``play`` (per joint, the backlash between a drive, whose encoder gives θ, and its
    axis) the estimate sees the axes where the dead band puts them (``follow_play``), not the
    drives: a drive reversing inside its play moves nothing in the image, and fed as motion
    that taught Ĵ that the axis does not move the image — the law, damped by L, then
    commanded almost nothing along it and stalled (the SEM at ×1000: 2 µm of play is 3.5 px;
    stopped 6.2 px short).
    """

    def __init__(self, J0: np.ndarray, forgetting: float = 0.95, p0: float = 1.0,
                 play: np.ndarray | None = None):
        self.J = np.array(J0, dtype=float)
        self.lam = forgetting
        self.P = np.eye(self.J.shape[1]) * p0
        self.play = None if play is None else np.asarray(play, dtype=float)
        if self.play is not None and self.play.shape != (self.J.shape[1],):
            raise ValueError(f'play needs {self.J.shape[1]} values, not {self.play.size}')
        self.axes: np.ndarray | None = None     # the axes behind their play
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray, float] | None = None

    def update(self, theta: np.ndarray, error: np.ndarray, target: np.ndarray,
               t: float) -> np.ndarray:
        """Feed the joints θ_k, the error e_k = f_k − f*_k, the target f*_k at time t."""
        theta, error, target = (np.asarray(x, dtype=float) for x in (theta, error, target))
        if self.play is not None:
            self.axes = theta.copy() if self.axes is None else \
                follow_play(self.axes, theta, self.play)
            theta = self.axes
        if self._last is not None:
            th0, e0, f0, t0 = self._last
            h = theta - th0
            ht = t - t0
            de = error - e0
            de_dt = -(target - f0) / ht if ht > 0 else np.zeros_like(error)   # eq. 13
            denom = self.lam + h @ self.P @ h
            if np.linalg.norm(h) > 0 and denom > 0:
                innovation = de - self.J @ h - de_dt * ht
                self.J = self.J + np.outer(innovation, h @ self.P) / denom      # eq. 11
                self.P = (self.P - np.outer(self.P @ h, h @ self.P) / denom) / self.lam  # 12
        self._last = (theta, error, target, t)
        return self.J


# -- stereo PBVS -----------------------------------------------------------------------------

def pbvs_velocity(s: np.ndarray, s_star: np.ndarray, gain: float, c1_M_w: np.ndarray,
                  prismatic_axes: np.ndarray) -> np.ndarray:
    """q̇ = −λ (c1 M_w)⁻¹ e (eq. 19): the camera-1 error rotated into the world (robot
    base) frame, then to prismatic joint velocities with the kinematic model."""
    e = np.asarray(s, dtype=float) - np.asarray(s_star, dtype=float)
    v_world = -gain * (np.linalg.inv(c1_M_w)[:3, :3] @ e)
    return np.linalg.solve(prismatic_axes, v_world)
