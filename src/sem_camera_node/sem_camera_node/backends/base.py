"""The interface between the SEM node and a microscope (ROS-free).

A backend scans frames and owns the column: working distance, magnification, dwell time,
degauss. The node only converts its results into messages. ``acquire`` blocks until the frame
is complete in the backend's time base (wall time for hardware; the injected clock — ROS time
— for the simulator), so a frame is never published before it could have been scanned, and a
working-distance change made between two ``acquire`` calls is never inside a frame.
"""

from __future__ import annotations

import abc
import importlib
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ['Acquisition', 'BackendError', 'Capabilities', 'ColumnState', 'SemBackend',
           'backend_names', 'create_backend']


class BackendError(RuntimeError):
    """The microscope refused or failed an operation; the message says which and why."""


@dataclass(frozen=True)
class Capabilities:
    name: str
    simulated: bool
    working_distance: bool = True
    magnification: bool = True
    focus_steps: bool = True
    degauss: bool = False
    stigmator: bool = False         # /sem/stigmator_cmd is obeyed
    truth: bool = False             # publishes /sim/sem_truth
    bits: tuple[int, ...] = (8,)
    max_size: tuple[int, int] = (4096, 4096)
    dwell_range: tuple[float, float] = (25e-9, 1e-3)


@dataclass(frozen=True)
class ColumnState:
    """The state a frame was scanned with (the /sem/state fields, SI units)."""

    working_distance: float
    magnification: float
    pixel_size: float
    dwell_time: float
    focus_step: float
    beam_current: float
    aperture: float
    stigmator_x: float = math.nan   # [m of focal difference]; NaN: no stigmator to report
    stigmator_y: float = math.nan


@dataclass
class Acquisition:
    image: np.ndarray                 # (height, width) uint8 or uint16
    state: ColumnState
    stamp: float                      # s in the backend's time base: the middle of the scan
    period: float                     # s the frame took (scan + flyback)
    truth: dict[str, float] | None = None
    timings: dict[str, float] = field(default_factory=dict)


class SemBackend(abc.ABC):
    """One microscope. Every method either does what it says or raises BackendError."""

    @abc.abstractmethod
    def capabilities(self) -> Capabilities: ...

    @abc.abstractmethod
    def acquire(self, width: int, height: int, dwell_time: float) -> Acquisition:
        """Scan one frame with the current column settings and return it."""

    @abc.abstractmethod
    def working_distance(self) -> float: ...

    @abc.abstractmethod
    def set_working_distance(self, wd: float) -> None: ...

    @abc.abstractmethod
    def magnification(self) -> float: ...

    @abc.abstractmethod
    def set_magnification(self, magnification: float) -> None: ...

    def degauss(self) -> None:
        raise BackendError(f'{self.capabilities().name}: degauss is not supported')

    def stigmator(self) -> tuple[float, float]:
        """The two stigmator axes (0°/90°, 45°/135°) [m of focal difference]."""
        return math.nan, math.nan

    def set_stigmator(self, x: float, y: float) -> None:
        raise BackendError(f'{self.capabilities().name}: no stigmator')

    def abort(self) -> None:
        """Abort a scan in progress (from another thread); acquire then raises."""

    def close(self) -> None:
        """Release the microscope."""


# name -> "module:class"
BACKENDS = {
    'sim': 'sem_camera_node.backends.sim:SimBackend',
    'fibsem': 'sem_camera_node.backends.fibsem_backend:FibsemBackend',
}


def backend_names() -> list[str]:
    return list(BACKENDS)


def create_backend(name: str, **kwargs) -> SemBackend:
    if name not in BACKENDS:
        raise BackendError(f'unknown backend {name!r}; valid: {", ".join(BACKENDS)}')
    module, cls = BACKENDS[name].split(':')
    try:
        factory = getattr(importlib.import_module(module), cls)
    except ImportError as exc:
        raise BackendError(f'backend {name} is not installed: {exc}') from None
    return factory(**kwargs)
