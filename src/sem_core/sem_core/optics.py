"""SEM optics relations shared by the simulator and the focus/servo algorithms (SI units).

Geometry: parallel projection; pixel size = field width / image width with field width =
screen width / magnification. Focus: beam semi-angle θ = atan(A / 2W) ≈ A / 2W; a point at
distance Δz from the focal plane is hit by a beam disc of diameter ≈ 2θ|Δz| (Gaussian
σ = diameter / 4) on top of the in-focus probe. Depth of field DOF = 2ρW/(AM) (Jasim et al.,
eq. 12), where ρ, the screen resolution, is the blur diameter accepted as sharp: two pixels
(the paper defines the DOF edge as the beam diameter reaching two pixel diameters), so
ρ = 2 · screen width / image width.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    'ELEMENTARY_CHARGE',
    'SCREEN_WIDTH',
    'FocusStepScale',
    'blur_sigma',
    'depth_of_field',
    'depth_of_field_of_pixel',
    'field_width',
    'pixel_size',
    'primaries_per_pixel',
    'semi_angle',
]

ELEMENTARY_CHARGE = 1.602176634e-19   # C
# Screen width of the default instrument [m]: with 512-pixel frames it gives a field of
# 35 µm at ×8300 (the autofocus paper's 30 µm scale bar) and the paper's depths of field
# within 10 % at ×8300 and ×3800 (aperture 100 µm, W 9.6 mm).
SCREEN_WIDTH = 0.29


def field_width(magnification: float, screen_width: float = SCREEN_WIDTH) -> float:
    return screen_width / magnification


def pixel_size(magnification: float, width: int, screen_width: float = SCREEN_WIDTH) -> float:
    return screen_width / (magnification * width)


def semi_angle(aperture: float, working_distance: float) -> float:
    return math.atan(aperture / (2.0 * working_distance))


def depth_of_field(aperture: float, working_distance: float, magnification: float,
                   width: int, screen_width: float = SCREEN_WIDTH) -> float:
    """2ρW/(AM) with ρ = 2 · screen_width / width (blur of two pixels)."""
    rho = 2.0 * screen_width / width
    return 2.0 * rho * working_distance / (aperture * magnification)


def depth_of_field_of_pixel(pixel_size: float, working_distance: float,
                           aperture: float) -> float:
    """The same DOF from a frame's own pixel size: 2ρW/(AM) with ρ/M = 2 pixels."""
    return 4.0 * pixel_size * working_distance / aperture


def blur_sigma(defocus, aperture: float, working_distance: float, probe_diameter: float):
    """Gaussian σ [m] of the beam spot at ``defocus`` [m] (scalar or array) from focus."""
    theta = semi_angle(aperture, working_distance)
    return np.sqrt((probe_diameter / 4.0) ** 2 + (theta * np.abs(defocus) / 2.0) ** 2)


def primaries_per_pixel(beam_current: float, dwell_time: float) -> float:
    """n = I τ / e (100 pA × 180 ns ≈ 112)."""
    return beam_current * dwell_time / ELEMENTARY_CHARGE


@dataclass(frozen=True)
class FocusStepScale:
    """The scan generator's coarse focus steps (Jasim et al., eq. 13).

    WD = ``wd_far`` at or below ``step_far``, ``wd_near`` at or above ``step_near``, and a
    4th-order polynomial in t = (centre − F) / span between (coefficients c0…c4 in metres,
    centre and span from the two ends). The default is monotonic, meets both ends exactly
    and has about 10 µm per step near WD 9.6 mm, a few steps per depth of field at ×8300.
    """

    steps: int = 4000
    step_far: int = 813
    step_near: int = 1713
    wd_far: float = 50e-3
    wd_near: float = 1e-3
    coefficients: tuple[float, ...] = (9.6e-3, 9.0e-3, 53.6e-3, 160.0e-3, 40.0e-3)
    # the inverse's table, set by __post_init__
    _table_steps: np.ndarray = field(init=False, repr=False, compare=False,
                                     default_factory=lambda: np.empty(0))
    _table_wd: np.ndarray = field(init=False, repr=False, compare=False,
                                  default_factory=lambda: np.empty(0))

    def __post_init__(self):
        if len(self.coefficients) != 5:
            raise ValueError('focus-step polynomial needs 5 coefficients (4th order)')
        if not self.step_far < self.step_near:
            raise ValueError('step_far must be below step_near')
        f = np.arange(self.step_far, self.step_near + 1)
        w = self._poly(f)
        if np.any(np.diff(w) >= 0):
            raise ValueError('focus-step polynomial is not monotonically decreasing')
        for end, want in ((self.step_far, self.wd_far), (self.step_near, self.wd_near)):
            if abs(float(self._poly(np.array([end]))[0]) - want) > 1e-6:
                raise ValueError(f'focus-step polynomial does not meet {want} m at step {end}')
        object.__setattr__(self, '_table_steps', f.astype(float))
        object.__setattr__(self, '_table_wd', w)

    def _poly(self, f):
        centre = 0.5 * (self.step_far + self.step_near)
        span = float(self.step_near - self.step_far)
        t = (centre - np.asarray(f, dtype=float)) / span
        return sum(c * t ** k for k, c in enumerate(self.coefficients))

    def wd(self, step: float) -> float:
        """Working distance [m] of a (possibly fractional) step."""
        if step <= self.step_far:
            return self.wd_far
        if step >= self.step_near:
            return self.wd_near
        return float(self._poly(np.array([step]))[0])

    def step(self, wd: float) -> float:
        """Fractional step that gives ``wd`` (clamped to the scale's ends)."""
        w = self._table_wd[::-1]
        f = self._table_steps[::-1]
        return float(np.interp(wd, w, f))

    def wd_per_step(self, wd: float) -> float:
        """|dWD/dF| [m per step] at ``wd``."""
        f = self.step(wd)
        return abs(self.wd(f + 0.5) - self.wd(f - 0.5))
