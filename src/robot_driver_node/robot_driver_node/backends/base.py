"""The interface between the robot node and a motion controller (ROS-free).

A backend owns the axes: it moves them (absolute, relative, at a velocity, or tracking a
streamed set-point with a velocity feed-forward, which is how the node plays trajectories),
stops and enables them, reads them back and states its limits. The node validates every
command against ``limits()`` before it reaches a backend, so a backend only sees commands that
are in range. ``update(t)`` is called at the node's publication rate with the ROS time: the
simulator integrates its dynamics up to it; a hardware backend polls its controller.
"""

from __future__ import annotations

import abc
import importlib
from dataclasses import dataclass

import numpy as np

__all__ = ['JointLimits', 'RobotBackend', 'RobotCapabilities', 'RobotError', 'backend_names',
           'create_backend']


class RobotError(RuntimeError):
    """The controller refused or failed an operation; the message says which and why."""


@dataclass(frozen=True)
class JointLimits:
    lower: np.ndarray             # m or rad (ignored for continuous joints)
    upper: np.ndarray
    continuous: np.ndarray        # bool: no stroke (the rotation stage)
    max_velocity: np.ndarray      # m/s or rad/s
    max_acceleration: np.ndarray  # m/s² or rad/s²


@dataclass(frozen=True)
class RobotCapabilities:
    name: str
    simulated: bool
    joints: tuple[str, ...]
    truth: bool = False           # true joint positions and TCP pose (simulation)


class RobotBackend(abc.ABC):
    @abc.abstractmethod
    def capabilities(self) -> RobotCapabilities: ...

    @abc.abstractmethod
    def limits(self) -> JointLimits: ...

    @abc.abstractmethod
    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured positions and velocities."""

    @abc.abstractmethod
    def move_absolute(self, q: np.ndarray) -> None: ...

    def move_relative(self, dq: np.ndarray) -> None:
        self.move_absolute(self.read()[0] + np.asarray(dq, dtype=float))

    @abc.abstractmethod
    def set_velocity(self, v: np.ndarray) -> None: ...

    @abc.abstractmethod
    def track(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Follow a streamed set-point q with velocity feed-forward qd."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Halt every axis as fast as it can and hold."""

    @abc.abstractmethod
    def enable(self, on: bool) -> None: ...

    @abc.abstractmethod
    def enabled(self) -> bool: ...

    @abc.abstractmethod
    def update(self, t: float) -> None:
        """Advance to time t [s] (simulation) or poll the controller."""

    def true_positions(self) -> np.ndarray | None:
        """The axes' real positions (simulation only)."""
        return None

    def close(self) -> None:
        """Release the controller (axes halted)."""


BACKENDS = {'sim': 'robot_driver_node.backends.sim:SimRobot'}


def backend_names() -> list[str]:
    return list(BACKENDS)


def create_backend(name: str, **kwargs) -> RobotBackend:
    if name not in BACKENDS:
        raise RobotError(f'unknown backend {name!r}; valid: {", ".join(BACKENDS)}')
    module, cls = BACKENDS[name].split(':')
    return getattr(importlib.import_module(module), cls)(**kwargs)
