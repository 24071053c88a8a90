"""The simulated 3P3R robot (ROS-free): per-axis dynamics, strokes, backlash and encoders.

Each axis follows its velocity target within its acceleration and velocity limits,
integrated in substeps of at most 1 ms. Targets come from the mode: a commanded velocity or
the tracking of a streamed set-point (velocity feed-forward plus a proportional term), both
through the axis' first-order response (``time_constant``); or the controller's own
point-to-point profile along the braking curve v = √(2 a |e|) (move, hold, stop). A linear
stage stops at its stroke end. Its encoder sits on the drive; between drive and stage there
is ``backlash`` play (a dead band), so the stage's true position, which the true kinematic
model turns into the TCP pose, differs from the measured one by up to half the play,
depending on the direction of approach. Encoders quantize to ``encoder_resolution`` after
normal noise of ``encoder_noise``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from robot_driver_node.backends.base import JointLimits, RobotBackend, RobotCapabilities
from sem_core.kinematics import KinematicModel
from sem_core.transmission import follow_play

__all__ = ['SimRobot', 'SimRobotConfig']

MAX_GAP = 1.0       # s: a larger step of time is a clock jump, not motion
SUBSTEP = 2.5e-3      # s (the lag is exact per step; the braking curve is discrete)
TRACK_GAIN = 50.0     # 1/s, proportional gain of set-point tracking


@dataclass
class SimRobotConfig:
    limits: JointLimits
    time_constant: float = 5e-3
    backlash: np.ndarray | None = None      # None: the model file's (KinematicModel.play)
    encoder_resolution: np.ndarray = field(
        default_factory=lambda: np.array([1e-9] * 3 + [1e-6] * 3))
    encoder_noise: np.ndarray = field(default_factory=lambda: np.array([1e-9] * 3 + [1e-6] * 3))
    initial: np.ndarray = field(default_factory=lambda: np.zeros(6))
    seed: int = 0


class SimRobot(RobotBackend):
    def __init__(self, model: KinematicModel, config: SimRobotConfig):
        self.model = model
        self.c = config
        self.lim = config.limits
        self.play = model.play if config.backlash is None else \
            np.asarray(config.backlash, dtype=float)
        n = model.nq
        self.rng = np.random.default_rng(config.seed)
        self.x = np.array(config.initial, dtype=float)     # drive (encoder side)
        self.stage = self.x.copy()                         # true axis positions
        self.v = np.zeros(n)
        self.mode = 'hold'
        self.v_cmd = np.zeros(n)
        self.target = self.x.copy()
        self.qd_ff = np.zeros(n)
        self._enabled = True
        self.t: float | None = None

    # -- interface -----------------------------------------------------------------------

    def capabilities(self) -> RobotCapabilities:
        return RobotCapabilities('sim', simulated=True, joints=tuple(self.model.names),
                                 truth=True)

    def limits(self) -> JointLimits:
        return self.lim

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        noisy = self.x + self.rng.normal(0.0, 1.0, self.x.size) * self.c.encoder_noise
        res = self.c.encoder_resolution
        return np.where(res > 0, np.round(noisy / np.where(res > 0, res, 1.0)) * res,
                        noisy), self.v.copy()

    def true_positions(self) -> np.ndarray:
        return self.stage.copy()

    def move_absolute(self, q: np.ndarray) -> None:
        self.mode, self.target = 'move', np.asarray(q, dtype=float).copy()

    def set_velocity(self, v: np.ndarray) -> None:
        self.mode, self.v_cmd = 'velocity', np.asarray(v, dtype=float).copy()

    def track(self, q: np.ndarray, qd: np.ndarray) -> None:
        self.mode = 'track'
        self.target = np.asarray(q, dtype=float).copy()
        self.qd_ff = np.asarray(qd, dtype=float).copy()

    def stop(self) -> None:
        self.mode = 'stop'

    def enable(self, on: bool) -> None:
        if not on:
            self.stop()
        self._enabled = bool(on)

    def enabled(self) -> bool:
        return self._enabled

    def update(self, t: float) -> None:
        if self.t is None:
            self.t = t
            return
        dt_total = t - self.t
        if dt_total <= 0:
            return
        if dt_total > MAX_GAP:
            # A jump of the clock (the first /clock after start-up under use_sim_time, or a
            # clock reset), not elapsed motion: the axes resume from where they are.
            self.t = t
            return
        if self._at_rest():
            self.t = t                  # nothing moves: no need to integrate
            return
        n = max(1, math.ceil(dt_total / SUBSTEP - 1e-9))
        dt = dt_total / n
        for _ in range(n):
            self._step(dt)
        self.t = t

    # -- dynamics ------------------------------------------------------------------------

    def _at_rest(self) -> bool:
        if np.any(self.v):
            return False
        if self.mode == 'hold':
            return bool(np.array_equal(self.x, self.target))
        return (self.mode == 'velocity' and not np.any(self.v_cmd)) or not self._enabled

    def _velocity_target(self, dt: float) -> np.ndarray:
        lim = self.lim
        if self.mode == 'velocity':
            return np.clip(self.v_cmd, -lim.max_velocity, lim.max_velocity)
        if self.mode == 'stop':
            if np.all(np.abs(self.v) < 1e-6 * lim.max_velocity):
                self.mode, self.target = 'hold', self.x.copy()
            return np.zeros_like(self.v)
        if self.mode == 'track':
            v = self.qd_ff + TRACK_GAIN * (self.target - self.x)
            return np.clip(v, -lim.max_velocity, lim.max_velocity)
        # 'move' and 'hold': the discrete braking curve. The speed v' at the end of this step
        # must still allow a stop (distance v'²/2a + v'·dt/2) in what is left after the step,
        # |e| − (|v| + v')·dt/2:  v'²/2a + v'·dt <= |e| − |v|·dt/2.
        e = self.target - self.x
        a = lim.max_acceleration
        room = np.maximum(np.abs(e) - np.abs(self.v) * dt / 2, 0.0)
        brake = np.sqrt((a * dt) ** 2 + 2 * a * room) - a * dt
        return np.sign(e) * np.minimum.reduce([lim.max_velocity, brake, np.abs(e) / dt])

    def _step(self, dt: float) -> None:
        lim = self.lim
        if not self._enabled and self.mode != 'stop':
            v_tgt = np.zeros_like(self.v)
        else:
            v_tgt = self._velocity_target(dt)
        # Velocity and tracking commands go through the axis' first-order response; the
        # point-to-point profiles (move, hold, stop) are the controller's own, acceleration-
        # limited and without lag, so they neither overshoot nor creep.
        lag = self.mode in ('velocity', 'track') and self.c.time_constant > 0
        a = 1.0 - math.exp(-dt / self.c.time_constant) if lag else 1.0
        dv = np.clip((v_tgt - self.v) * a, -lim.max_acceleration * dt, lim.max_acceleration * dt)
        v_new = np.clip(self.v + dv, -lim.max_velocity, lim.max_velocity)
        x_new = self.x + 0.5 * (self.v + v_new) * dt
        # Stroke ends: the axis stops there.
        bounded = ~lim.continuous
        over = bounded & ((x_new > lim.upper) | (x_new < lim.lower))
        if np.any(over):
            x_new = np.where(over, np.clip(x_new, lim.lower, lim.upper), x_new)
            v_new = np.where(over, 0.0, v_new)
        self.x, self.v = x_new, v_new
        # Backlash: the stage follows the drive with a dead band of the play.
        self.stage = follow_play(self.stage, self.x, self.play)
